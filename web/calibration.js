// The calibration page: drag the ROI's four corners on the frame; the server (BevWarp) makes
// the BEV and the check figures after each move, and saves the file with the project's writer.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const NAMES = ["TL", "TR", "BR", "BL"];
const overlay = document.getElementById("overlay");
let state = null;          // the newest answer of the API
let corners = [];          // the corners as the page shows them, in frame pixels
let dragging = -1;
let sending = false, pending = false;

async function api(method, path, body) {
  const options = { method, headers: {} };
  if (body !== undefined) {
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  const response = await fetch(path, options);
  const answer = await response.json();
  return { ok: response.ok, answer };
}

// keepCorners: a corner is still moving, or a newer position is on its way; this answer is already older.
function show(answer, keepCorners = false) {
  state = answer;
  if (!keepCorners) corners = answer.frame_points.map((p) => p.slice());
  document.getElementById("camera").textContent =
    `${answer.camera_name}, ${answer.image_size[0]}x${answer.image_size[1]}, BEV ${answer.bev_size[0]}x${answer.bev_size[1]}`;
  document.getElementById("output").textContent = answer.output;
  document.getElementById("bev").src = `/api/bev.png?v=${answer.version}`;
  showProblem(answer.problem);
  showFigures(answer.check);
  showCorners(answer.points);
  showGround(answer);
  draw();
}

function showProblem(problem) {
  document.getElementById("problem-box").classList.toggle("hidden", !problem);
  document.getElementById("problem").textContent = problem || "";
  document.getElementById("save").disabled = Boolean(problem);
}

function showFigures(check) {
  const s = check.sampling;
  const rows = [
    ["near edge, across", s.near_across.toFixed(2)],
    ["near edge, in depth", s.near_in_depth.toFixed(2)],
    ["far edge, across", s.far_across.toFixed(2)],
    ["far edge, in depth", s.far_in_depth.toFixed(2)],
    ["anti-aliased sub-grid", check.antialias_subsamples.join("x")],
    ["ROI area", `${Math.round(check.roi_area_px)} px² (${(100 * check.roi_share).toFixed(1)}%)`],
  ];
  const table = document.getElementById("figures");
  table.replaceChildren(row(["frame px per BEV px", ""], true), ...rows.map((r) => row(r)));
  document.getElementById("warnings").replaceChildren(...check.warnings.map((text) => {
    const item = document.createElement("li");
    item.textContent = text;
    return item;
  }));
}

function row(cells, heading = false) {
  const tr = document.createElement("tr");
  cells.forEach((text, i) => {
    const td = document.createElement("td");
    td.textContent = text;
    if (i > 0) td.className = "number";
    if (heading) td.style.color = "var(--dim)";
    tr.appendChild(td);
  });
  return tr;
}

function showCorners(points) {
  document.getElementById("corners").replaceChildren(
    ...points.map((p, i) => row([NAMES[i], `${p[0].toFixed(1)}, ${p[1].toFixed(1)}`])));
}

function showGround(answer) {
  document.getElementById("ground-box").classList.toggle("hidden", !answer.has_intrinsics);
  document.getElementById("mode").textContent = answer.mode === "ground"
    ? "The ROI is this rectangle on a flat road." : "The ROI is the dragged corners; Apply makes it this rectangle on the road.";
  if (!answer.ground) return;
  const form = document.getElementById("ground");
  for (const [name, value] of Object.entries(answer.ground)) {
    if (form.elements[name] && document.activeElement !== form.elements[name]) form.elements[name].value = value;
  }
}

function draw() {
  const [width, height] = state.image_size;
  overlay.setAttribute("viewBox", `0 0 ${width} ${height}`);
  const radius = Math.max(8, width / 90);
  const outline = document.createElementNS(SVG, "polygon");
  // The server's outline follows the lens; while a corner moves, the straight quadrilateral stands in.
  const points = dragging >= 0 || state.problem ? corners : state.frame_outline;
  outline.setAttribute("points", points.map((p) => p.join(",")).join(" "));
  outline.setAttribute("class", state.problem ? "outline invalid" : "outline");
  outline.setAttribute("stroke-width", radius / 4);
  const parts = [outline];
  // The wheel tracks follow the ROI; while a corner moves or the ROI is refused, the last ones would mislead.
  const tracks = dragging >= 0 || state.problem ? null : state.tracks;
  for (const [name, strip] of Object.entries(tracks ? tracks.strips : {})) {
    const polygon = document.createElementNS(SVG, "polygon");
    polygon.setAttribute("points", strip.frame_outline.map((p) => p.join(",")).join(" "));
    polygon.setAttribute("class", `track ${name}`);
    polygon.setAttribute("stroke-width", radius / 4);
    parts.push(polygon);
  }
  drawBevTracks(tracks);
  corners.forEach((p, i) => {
    const handle = document.createElementNS(SVG, "circle");
    handle.setAttribute("cx", p[0]);
    handle.setAttribute("cy", p[1]);
    handle.setAttribute("r", radius);
    handle.setAttribute("stroke-width", radius / 4);
    handle.setAttribute("class", i === dragging ? "handle dragging" : "handle");
    handle.dataset.corner = NAMES[i];
    handle.addEventListener("pointerdown", (event) => startDrag(event, i));
    const label = document.createElementNS(SVG, "text");
    label.setAttribute("x", p[0] + 1.4 * radius);
    label.setAttribute("y", p[1] - 1.4 * radius);
    label.setAttribute("font-size", 2.2 * radius);
    label.setAttribute("stroke-width", radius / 3);
    label.setAttribute("class", "corner-name");
    label.textContent = NAMES[i];
    parts.push(handle, label);
  });
  overlay.replaceChildren(...parts);
}

// Each strip's BEV columns as lines on the BEV image, named; and the file's metres under it.
function drawBevTracks(tracks) {
  const svg = document.getElementById("bev-tracks");
  const [width, height] = state.bev_size;
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  svg.setAttribute("preserveAspectRatio", "none");
  const parts = [];
  for (const [name, strip] of Object.entries(tracks ? tracks.strips : {})) {
    for (const column of strip.bev_columns) {
      const line = document.createElementNS(SVG, "line");
      // Pixel centres at integers: column c spans c - 0.5 ... c + 0.5 of the image's width.
      line.setAttribute("x1", column + 0.5);
      line.setAttribute("x2", column + 0.5);
      line.setAttribute("y1", 0);
      line.setAttribute("y2", height);
      line.setAttribute("class", `track ${name}`);
      line.setAttribute("stroke-width", 2);
      parts.push(line);
    }
    const label = document.createElementNS(SVG, "text");
    label.setAttribute("x", (strip.bev_columns[0] + strip.bev_columns[1]) / 2 + 0.5);
    label.setAttribute("y", 24);
    label.setAttribute("text-anchor", "middle");
    label.setAttribute("font-size", 18);
    label.setAttribute("stroke-width", 4);
    label.setAttribute("class", `track-name ${name}`);
    label.textContent = name;
    parts.push(label);
  }
  svg.replaceChildren(...parts);
  const text = document.getElementById("tracks");
  text.classList.toggle("hidden", !tracks);
  text.textContent = tracks ? `wheel tracks ${tracks.track_width_m} m apart, strips ${tracks.strip_width_m} m wide` : "";
}

function framePoint(event) {
  const point = overlay.createSVGPoint();
  point.x = event.clientX;
  point.y = event.clientY;
  const local = point.matrixTransform(overlay.getScreenCTM().inverse());
  return [Math.round(local.x * 10) / 10, Math.round(local.y * 10) / 10];
}

function startDrag(event, index) {
  dragging = index;
  overlay.setPointerCapture(event.pointerId);
  event.preventDefault();
}

overlay.addEventListener("pointermove", (event) => {
  if (dragging < 0) return;
  corners[dragging] = framePoint(event);
  draw();
  sendCorners();
});

function endDrag(event) {
  if (dragging < 0) return;
  corners[dragging] = framePoint(event);
  dragging = -1;
  sendCorners();
}
overlay.addEventListener("pointerup", endDrag);
overlay.addEventListener("pointercancel", endDrag);

// One request in flight at a time; the newest corners go as soon as it returns.
async function sendCorners() {
  if (sending) { pending = true; return; }
  sending = true;
  const sent = corners.map((p) => p.slice());
  const { ok, answer } = await api("PUT", "/api/roi", { frame_points: sent });
  sending = false;
  const newer = pending || dragging >= 0;
  if (ok) show(answer, newer);
  else refused(answer.error);
  if (pending) { pending = false; sendCorners(); }
}

function refused(message) {
  state.problem = message;
  showProblem(message);
  document.getElementById("save-result").textContent = "";
  draw();
}

document.getElementById("ground").addEventListener("submit", async (event) => {
  event.preventDefault();
  const body = {};
  for (const input of event.target.querySelectorAll("input")) {
    if (input.value !== "") body[input.name] = Number(input.value);
  }
  const { ok, answer } = await api("PUT", "/api/ground", body);
  if (ok) show(answer);
  else refused(answer.error);
});

document.getElementById("save").addEventListener("click", async () => {
  const result = document.getElementById("save-result");
  const { ok, answer } = await api("POST", "/api/save", {});
  result.className = ok ? "fine" : "problem";
  result.textContent = ok ? `wrote ${answer.saved}` : answer.error;
  if (ok) show(answer);
});

api("GET", "/api/calibration").then(({ answer }) => show(answer));
