// Reads a RoadFriction MCAP file (siwnet-infer or siwnet-stream -o FILE.mcap) with Foxglove's MCAP
// stream reader, as Foxglove's own tools do, and prints one JSON line per RoadFriction message and
// per RoadFrictionTracks message (a model and camera file with wheel tracks: "type" says which; a
// tracks line has one array entry per track, in the order of its "track"), then one line
// {"end": ...}: whether the file was complete (footer read), its Statistics message count, and how
// many bytes at its end were not a complete record (a file cut short by a kill).
//
//   node examples/mcap_reader/read_friction.js friction.mcap
//
// Install: npm ci --ignore-scripts (in this folder; `make install-dev` does it).
"use strict";

const fs = require("node:fs");
const { McapStreamReader } = require("@mcap/core");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const fzstd = require("fzstd");

const FRICTION_TYPE = "siwnet_msgs/msg/RoadFriction";
const TRACKS_TYPE = "siwnet_msgs/msg/RoadFrictionTracks";

function number(value) {
  return Number.isFinite(value) ? value : null; // JSON has no NaN: a message without numbers
}

function numbers(values) {
  return Array.from(values, number);
}

// The fields of one message as a JSON object, by its type.
function fields(type, message) {
  if (type === TRACKS_TYPE) {
    return {
      track: message.track,
      friction: numbers(message.friction),
      sigma: numbers(message.sigma),
      lower: numbers(message.lower),
      upper: numbers(message.upper),
      interval_level: number(message.interval_level),
    };
  }
  return { friction: number(message.friction), lower: number(message.lower), upper: number(message.upper) };
}

function main(path) {
  const reader = new McapStreamReader({
    validateCrcs: true,
    decompressHandlers: {
      zstd: (data, size) => fzstd.decompress(data, new Uint8Array(Number(size))),
    },
  });
  reader.append(fs.readFileSync(path));
  const decoders = new Map(); // channel id -> MessageReader
  const schemas = new Map();
  let statistics = null;
  let messages = 0;
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Schema") {
      schemas.set(record.id, record);
    } else if (record.type === "Channel") {
      const schema = schemas.get(record.schemaId);
      const known = schema && (schema.name === FRICTION_TYPE || schema.name === TRACKS_TYPE);
      if (known && record.messageEncoding === "cdr") {
        const text = new TextDecoder().decode(schema.data);
        const reader = new MessageReader(parse(text, { ros2: true }));
        decoders.set(record.id, { topic: record.topic, type: schema.name, reader });
      }
    } else if (record.type === "Message" && decoders.has(record.channelId)) {
      const { topic, type, reader: decoder } = decoders.get(record.channelId);
      const message = decoder.readMessage(record.data);
      messages += 1;
      console.log(JSON.stringify({
        topic,
        type,
        sequence: record.sequence,
        log_time_ns: record.logTime.toString(),
        stamp: { sec: message.header.stamp.sec, nanosec: message.header.stamp.nanosec },
        status: message.status,
        ...fields(type, message),
        reason: message.reason,
      }));
    } else if (record.type === "Statistics") {
      statistics = Number(record.messageCount);
    }
  }
  console.log(JSON.stringify({
    end: { complete: reader.done(), messages, statistics_message_count: statistics, unread_bytes: reader.bytesRemaining() },
  }));
}

if (process.argv.length !== 3) {
  console.error("usage: node read_friction.js FILE.mcap");
  process.exit(2);
}
try {
  main(process.argv[2]);
} catch (error) {
  console.error(`read_friction.js: ${process.argv[2]}: ${error.message}`);
  process.exit(1);
}
