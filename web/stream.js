// The stream page: polls the record history, shows the newest numbers and status, redraws
// the friction plot with its interval band, and fetches the annotated frame when a newer
// estimate exists (the server draws it only then).
"use strict";

const POLL_MS = 400;
const FRAME_MS = 400;      // at most this often a new picture
// The plot's width: the last five minutes, or ?minutes=N (1 to 10, what the server keeps).
const PLOT_SPAN_S = 60 * Math.min(10, Math.max(1, Number(new URLSearchParams(location.search).get("minutes")) || 5));
let after = -1, records = [], now = 0, level = 0.9;
let shownSeq = null, frameBusy = false, lastFrame = 0;

function row(name, value) {
  const tr = document.createElement("tr");
  const a = document.createElement("td"), b = document.createElement("td");
  a.textContent = name;
  b.textContent = value;
  b.className = "number";
  tr.append(a, b);
  return tr;
}

function fixed(value, digits = 3) {
  return value === null || value === undefined ? "-" : value.toFixed(digits);
}

// A gauge's bar: the interval as a band and the friction as a mark on the 0..1 range (empty without numbers).
function showBar(gauge, friction, lower, upper) {
  const bar = gauge.querySelector(".bar");
  const empty = friction === null || friction === undefined;
  bar.classList.toggle("empty", empty);
  if (empty) return;
  const share = (f) => `${(100 * Math.min(1, Math.max(0, f))).toFixed(2)}%`;
  const band = bar.querySelector(".band");
  band.style.left = share(lower);
  band.style.width = `calc(${share(upper - lower)} - 4px)`;
  bar.querySelector(".point").style.left = share(friction);
}

// The wheel tracks' gauges, shown only when the record has the track keys (a run with tracks): the
// same numbers, interval and status text and colour as the whole road's.
function showTracks(record) {
  const tracks = "friction_left" in record;
  document.getElementById("roi-title").textContent = tracks ? "whole road" : "road";
  for (const track of ["left", "right"]) {
    const gauge = document.getElementById(`gauge-${track}`);
    gauge.classList.toggle("hidden", !tracks);
    if (!tracks) continue;
    const friction = record[`friction_${track}`], lower = record[`lower_${track}`], upper = record[`upper_${track}`];
    document.getElementById(`friction-${track}`).textContent = fixed(friction, 2);
    document.getElementById(`interval-${track}`).textContent = friction === null ? "no estimate" :
      `${Math.round(level * 100)}% [${fixed(lower, 2)}, ${fixed(upper, 2)}]`;
    const status = document.getElementById(`status-${track}`);
    status.textContent = record.status;
    status.className = `status ${record.status}`;
    showBar(gauge, friction, lower, upper);
  }
}

function showNewest(record) {
  const status = document.getElementById("status");
  status.textContent = record.status;
  status.className = `status ${record.status}`;
  document.getElementById("when").textContent = record.capture_utc ? `frame ${record.frame}, ${record.capture_utc}` : "";
  document.getElementById("friction").textContent = fixed(record.friction, 2);
  document.getElementById("interval").textContent = record.lower === null ? "no estimate" :
    `${Math.round(level * 100)}% interval [${fixed(record.lower, 2)}, ${fixed(record.upper, 2)}], grip ${fixed(record.grip, 2)}`;
  showBar(document.getElementById("gauge-roi"), record.friction, record.lower, record.upper);
  showTracks(record);
  document.getElementById("numbers").replaceChildren(
    row("seq", record.seq), row("friction", fixed(record.friction)), row("sigma", fixed(record.sigma)),
    row("lower", fixed(record.lower)), row("upper", fixed(record.upper)), row("grip", fixed(record.grip)),
    row("frame age", record.age_ms === null ? "-" : `${record.age_ms.toFixed(1)} ms`),
    row("latency", record.latency_ms === null ? "-" : `${record.latency_ms.toFixed(1)} ms`),
    row("dropped", record.dropped));
  document.getElementById("error").textContent = record.error;
}

function drawPlot() {
  const canvas = document.getElementById("plot");
  const scale = window.devicePixelRatio || 1;
  const width = canvas.clientWidth, height = canvas.clientHeight;
  canvas.width = width * scale;
  canvas.height = height * scale;
  const g = canvas.getContext("2d");
  g.scale(scale, scale);
  const left = 40, right = width - 10, top = 10, bottom = height - 24;
  const x = (t) => left + (right - left) * (1 + (t - now) / PLOT_SPAN_S);
  const y = (f) => bottom - (bottom - top) * f;
  g.fillStyle = "#9aa0a6";
  g.strokeStyle = "#3c4043";
  g.font = "12px system-ui, sans-serif";
  g.lineWidth = 1;
  for (const f of [0, 0.25, 0.5, 0.75, 1]) {
    g.beginPath(); g.moveTo(left, y(f)); g.lineTo(right, y(f)); g.stroke();
    g.fillText(f.toFixed(2), 4, y(f) + 4);
  }
  for (let minutes = 0; minutes <= PLOT_SPAN_S / 60; minutes++) {
    const at = x(now - 60 * minutes);
    g.fillText(minutes === 0 ? "now" : `-${minutes} min`, at - 14, height - 6);
  }
  // Runs of consecutive estimates: an error or stale record breaks the band and the line.
  const runs = [];
  let run = [];
  for (const r of records) {
    if (r.friction === null) { if (run.length) runs.push(run); run = []; } else run.push(r);
  }
  if (run.length) runs.push(run);
  for (const part of runs) {
    g.fillStyle = "rgba(66, 133, 244, 0.30)";
    g.beginPath();
    part.forEach((r, i) => (i ? g.lineTo(x(r.t), y(r.upper)) : g.moveTo(x(r.t), y(r.upper))));
    for (let i = part.length - 1; i >= 0; i--) g.lineTo(x(part[i].t), y(part[i].lower));
    g.closePath(); g.fill();
    g.strokeStyle = "#e8eaed"; g.lineWidth = 2;
    g.beginPath();
    part.forEach((r, i) => (i ? g.lineTo(x(r.t), y(r.friction)) : g.moveTo(x(r.t), y(r.friction))));
    if (part.length === 1) g.lineTo(x(part[0].t) + 1, y(part[0].friction));
    g.stroke();
  }
  for (const r of records) {  // error and stale records as red ticks along the bottom
    if (r.friction !== null) continue;
    g.fillStyle = "#ef5350";
    g.fillRect(x(r.t) - 1, bottom - 6, 2, 6);
  }
}

function refreshFrame(seq) {
  if (seq === null || seq === shownSeq || frameBusy || performance.now() - lastFrame < FRAME_MS) return;
  frameBusy = true;
  lastFrame = performance.now();
  const image = document.getElementById("frame");
  image.onload = () => {
    frameBusy = false;
    shownSeq = seq;
    image.classList.remove("hidden");
    document.getElementById("no-frame").classList.add("hidden");
  };
  image.onerror = () => { frameBusy = false; };
  image.src = `/api/frame.jpg?seq=${seq}`;
}

async function poll() {
  try {
    const response = await fetch(`/api/history?after=${after}`);
    const answer = await response.json();
    now = answer.now;
    level = answer.interval_level;
    records = records.concat(answer.records).filter((r) => r.t >= now - PLOT_SPAN_S);
    if (answer.records.length) {
      after = answer.records[answer.records.length - 1].seq;
      showNewest(answer.records[answer.records.length - 1]);
    }
    document.getElementById("plot-title").textContent =
      `Friction and its ${Math.round(level * 100)}% interval, last ${PLOT_SPAN_S === 60 ? "minute" : `${PLOT_SPAN_S / 60} minutes`}`;
    drawPlot();
    refreshFrame(answer.estimated_seq);
  } catch (error) {
    const status = document.getElementById("status");
    status.textContent = "no connection";
    status.className = "status stale";
  }
  setTimeout(poll, POLL_MS);
}

poll();
