// A baked SIWNet model (siwnet bake) from Node.js: raw frame bytes in, friction, interval and grip out.
//
//   node friction.js MODEL.onnx FRAME.bgr [FRAME.bgr ...]
//
// A frame file holds the camera's pixels exactly as the model takes them: H x W x 3 bytes
// (BGR or RGB, as baked) or H*3/2 x W bytes of NV12; or it is a JPEG (.jpg, .jpeg) of the
// camera, decoded with jpeg-js (pure JavaScript) for a BGR or RGB model of scale 1. Prints
// one JSON line per frame.
"use strict";
const fs = require("fs");
const jpeg = require("jpeg-js");
const ort = require("onnxruntime-node");

async function main(argv) {
  if (argv.length < 2) {
    console.error("usage: node friction.js MODEL.onnx FRAME [FRAME ...]");
    return 2;
  }
  const session = await ort.InferenceSession.create(argv[0], { intraOpNumThreads: 2 });
  const meta = await readMetadata(argv[0]);
  if (meta["siwnet.input"] !== "frame") {
    console.error(`${argv[0]}: not a baked model (its input is not the camera frame): run siwnet bake`);
    return 2;
  }
  const [width, height] = meta["siwnet.frame_size"].split(",").map(Number);
  const nv12 = meta["siwnet.pixel_format"] === "nv12";
  const dims = nv12 ? [1, (height * 3) / 2, width] : [1, height, width, 3];
  const bytes = dims.reduce((a, b) => a * b, 1);
  const [low, high] = meta["siwnet.grip_range"].split(",").map(Number);
  let status = 0;
  for (const path of argv.slice(1)) {
    let data = fs.readFileSync(path);
    if (/\.jpe?g$/i.test(path)) {
      try {
        data = jpegFrame(data, meta, width, height);
      } catch (error) {
        console.error(`${path}: ${error.message}`);
        status = 1;
        continue;
      }
    }
    if (data.length !== bytes) {
      console.error(`${path}: ${data.length} bytes, the model takes ${bytes} (${dims.slice(1).join(" x ")})`);
      status = 1;
      continue;
    }
    const frame = new ort.Tensor("uint8", new Uint8Array(data.buffer, data.byteOffset, data.length), dims);
    const out = await session.run({ frame });
    const friction = out.friction.data[0];
    console.log(JSON.stringify({
      image: path, friction, sigma: out.sigma.data[0], lower: out.lower.data[0], upper: out.upper.data[0],
      grip: low + friction * (high - low),
    }));
  }
  return status;
}

// A JPEG as the model's pixels: decoded to RGB at full size, reordered to BGR where the model takes BGR.
function jpegFrame(data, meta, width, height) {
  if (meta["siwnet.pixel_format"] === "nv12" || meta["siwnet.frame_scale"] !== "1") {
    throw new Error("JPEG input needs a model baked for bgr or rgb at scale 1 (jpeg-js decodes at full size)");
  }
  const image = jpeg.decode(data, { useTArray: true, formatAsRGBA: false, maxResolutionInMP: 64 });
  if (image.width !== width || image.height !== height) {
    throw new Error(`JPEG is ${image.width}x${image.height}, the model is baked for ${width}x${height} frames`);
  }
  const pixels = Buffer.from(image.data.buffer, image.data.byteOffset, image.data.length);
  if (meta["siwnet.pixel_format"] === "bgr") {
    for (let i = 0; i < pixels.length; i += 3) {
      const red = pixels[i];
      pixels[i] = pixels[i + 2];
      pixels[i + 2] = red;
    }
  }
  return pixels;
}

// onnxruntime-node does not expose the model's metadata_props, so read them from the file:
// ModelProto field 14 (metadata_props) holds StringStringEntryProto {1: key, 2: value}.
async function readMetadata(path) {
  const buffer = fs.readFileSync(path);
  const metadata = {};
  let offset = 0;
  while (offset < buffer.length) {
    const [tag, afterTag] = varint(buffer, offset);
    const field = Number(tag >> 3n), wire = Number(tag & 7n);
    offset = afterTag;
    if (wire === 0) { offset = varint(buffer, offset)[1]; continue; }
    if (wire === 1) { offset += 8; continue; }
    if (wire === 5) { offset += 4; continue; }
    if (wire !== 2) throw new Error(`${path}: not an ONNX model`);
    const [length, start] = varint(buffer, offset);
    const end = start + Number(length);
    if (field === 14) {
      const entry = {};
      let at = start;
      while (at < end) {
        const [entryTag, afterEntryTag] = varint(buffer, at);
        const [entryLength, entryStart] = varint(buffer, afterEntryTag);
        entry[Number(entryTag >> 3n)] = buffer.toString("utf8", entryStart, entryStart + Number(entryLength));
        at = entryStart + Number(entryLength);
      }
      metadata[entry[1]] = entry[2];
    }
    offset = end;
  }
  return metadata;
}

function varint(buffer, offset) {
  let value = 0n, shift = 0n;
  for (;;) {
    const byte = buffer[offset++];
    value |= BigInt(byte & 0x7f) << shift;
    if ((byte & 0x80) === 0) return [value, offset];
    shift += 7n;
  }
}

main(process.argv.slice(2)).then((code) => { process.exitCode = code; }, (error) => {
  console.error(`friction.js: ${error.message.split("\n")[0]}`);
  process.exitCode = 2;
});
