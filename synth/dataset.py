"""Writing a synthetic data set: JPEG frames, labels.csv, metadata.jsonl and the camera file.

    DIR/frames/000000.jpg ...   the frames
    DIR/labels.csv              image,grip,timestamp,group (paths relative to DIR), plus
                                grip_left,grip_right when split scenes are asked for
    DIR/metadata.jsonl          one JSON object per frame: states, coverage, occlusion, lighting
    DIR/camera.yaml             the calibration the frames were drawn with

Frames are drawn in worker processes when asked; each frame depends only on the seed
and its index, so the output is the same for any number of workers.
"""

from __future__ import annotations

import csv
import io
import json
import multiprocessing
import os
import re
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2

from siwnet.calibration.calibration import Calibration
from siwnet.calibration.writing import save_calibration
from siwnet.regular_files import replacing
from siwnet.synth import SynthError
from siwnet.synth.drawing import FrameDrawer
from siwnet.synth.scene import FrameSpec, plan_frames
from siwnet.synth.split_scenes import with_splits
from siwnet.synth.view import CameraView, scaled_calibration

FRAMES_FOLDER = "frames"
LABELS_FILE = "labels.csv"
METADATA_FILE = "metadata.jsonl"
CAMERA_FILE = "camera.yaml"
FRAME_NAME = re.compile(r"^\d{6}\.jpg$")
LABELS_HEADER = ("image", "grip", "timestamp", "group")
TRACK_LABELS = ("grip_left", "grip_right")  # the wheel tracks of the camera file, with split scenes
MAX_FRAMES = 1_000_000  # the plan of every frame is held in memory


@dataclass(frozen=True)
class Summary:
    count: int
    seconds: float
    road_states: dict[str, int]
    occluded: int  # frames with any of the ROI hidden
    out_dir: Path


def write_dataset(
    out_dir: str | os.PathLike,
    count: int,
    seed: int,
    calibration: Calibration,
    calibration_path: str | os.PathLike | None = None,
    size: tuple[int, int] | None = None,
    workers: int = 1,
    quality: int = 90,
    overwrite: bool = False,
    progress=None,
    drive_frames: int | None = None,
    split_share: float | None = None,
) -> Summary:
    """Draw `count` frames of the data set `seed` into `out_dir`.

    `calibration_path` is the file `calibration` came from; it is copied as camera.yaml
    (a resized camera is written out instead). `progress(done, total)` is called now and then.
    `drive_frames` fixes the number of frames per drive (see `plan_frames`). `split_share`:
    that share of the drives are split scenes (split_scenes.py), and every frame is labelled
    per wheel track of the camera file too; None: neither (the data set of earlier releases).
    """
    out_dir = Path(out_dir)
    if not 1 <= count <= MAX_FRAMES:
        raise SynthError(f"count {count}: expected 1 ... {MAX_FRAMES} frames")
    if drive_frames is not None and drive_frames < 1:
        raise SynthError(f"frames per drive {drive_frames}: expected 1 or more")
    if not 1 <= quality <= 100:
        raise SynthError(f"JPEG quality {quality}: expected 1 ... 100")
    if size is not None and tuple(size) != calibration.image_size:
        calibration = scaled_calibration(calibration, *size)
        camera_source = None
    else:
        camera_source = Path(calibration_path) if calibration_path is not None else None
    CameraView(calibration, source=str(calibration_path or "calibration"))  # refuse a bad camera before any work
    if split_share is not None:
        if not 0.0 <= split_share <= 1.0:
            raise SynthError(f"split share {split_share}: expected a share of the drives from 0 to 1")
        if calibration.wheel_tracks is None:
            raise SynthError(
                f"{calibration_path or 'the camera'}: no wheel tracks to label split scenes by; "
                "add them with `siwnet calibrate tracks`"
            )
    camera_target = out_dir / CAMERA_FILE
    copy_camera = not (
        camera_source is not None and camera_target.exists() and _same_file(camera_source, camera_target)
    )
    _check_target(out_dir, overwrite, check_camera=copy_camera)

    frames_dir = out_dir / FRAMES_FOLDER
    frames_dir.mkdir(parents=True, exist_ok=True)
    if overwrite:
        for old in frames_dir.iterdir():
            if FRAME_NAME.match(old.name):
                old.unlink()

    plan = plan_frames(count, seed, drive_frames)
    tracks = split_share is not None
    if tracks:
        plan = with_splits(plan, seed, split_share)
    start = time.perf_counter()
    records = list(_draw_all(plan, calibration, frames_dir, quality, max(1, workers), progress, tracks))
    seconds = time.perf_counter() - start

    _write_text(out_dir / LABELS_FILE, _labels_text(records, tracks))
    _write_text(out_dir / METADATA_FILE, "".join(json.dumps(record, sort_keys=False) + "\n" for record in records))
    if copy_camera:
        if camera_source is None:
            save_calibration(calibration, camera_target)
        else:
            shutil.copyfile(camera_source, camera_target)
    states = Counter(record["road_state"] for record in records)
    occluded = sum(1 for record in records if record["occlusion"] > 0)
    return Summary(count=len(records), seconds=seconds, road_states=dict(states), occluded=occluded, out_dir=out_dir)


# --------------------------------------------------------------------------- drawing

_worker: dict = {}


def _start_worker(
    calibration: Calibration, frames_dir: Path, quality: int, single_thread: bool, tracks: bool = False
) -> None:
    if single_thread:
        cv2.setNumThreads(1)  # the processes are the parallelism; threads would only compete
    _worker["drawer"] = FrameDrawer(CameraView(calibration), track_labels=tracks)
    _worker["frames_dir"] = frames_dir
    _worker["quality"] = quality


def _draw_one(spec: FrameSpec) -> dict:
    frame = _worker["drawer"].draw(spec)
    name = f"{spec.index:06d}.jpg"
    ok, encoded = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, _worker["quality"]])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for frame {spec.index}")
    (_worker["frames_dir"] / name).write_bytes(encoded.tobytes())
    return {"image": f"{FRAMES_FOLDER}/{name}", **frame.metadata}


def _draw_all(
    plan: list[FrameSpec], calibration, frames_dir: Path, quality: int, workers: int, progress, tracks: bool = False
):
    total = len(plan)
    step = max(1, total // 20)
    if workers == 1 or total < 2 * workers:
        _start_worker(calibration, frames_dir, quality, single_thread=False, tracks=tracks)
        try:
            for done, spec in enumerate(plan, start=1):
                yield _draw_one(spec)
                if progress and (done % step == 0 or done == total):
                    progress(done, total)
        finally:
            _worker.clear()
        return
    # spawn, not fork: OpenCV's thread pool does not survive a fork reliably.
    context = multiprocessing.get_context("spawn")
    with context.Pool(
        workers, initializer=_start_worker, initargs=(calibration, frames_dir, quality, True, tracks)
    ) as pool:
        for done, record in enumerate(pool.imap(_draw_one, plan, chunksize=4), start=1):
            yield record
            if progress and (done % step == 0 or done == total):
                progress(done, total)


# ----------------------------------------------------------------------------- files


def _labels_text(records: list[dict], tracks: bool = False) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(LABELS_HEADER + (TRACK_LABELS if tracks else ()))
    for record in records:
        row = [record["image"], f"{record['grip']:.2f}", record["timestamp"], record["group"]]
        writer.writerow(row + ([f"{record[name]:.2f}" for name in TRACK_LABELS] if tracks else []))
    return buffer.getvalue()


def _write_text(path: Path, text: str) -> None:
    with replacing(path, "w", encoding="utf-8") as file:
        file.write(text)


def _check_target(out_dir: Path, overwrite: bool, check_camera: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise SynthError(f"{out_dir}: exists and is not a folder")
    if overwrite:
        return
    existing = [out_dir / name for name in (LABELS_FILE, METADATA_FILE) if (out_dir / name).exists()]
    if check_camera and (out_dir / CAMERA_FILE).exists():
        existing.append(out_dir / CAMERA_FILE)
    frames_dir = out_dir / FRAMES_FOLDER
    if frames_dir.is_dir() and any(FRAME_NAME.match(path.name) for path in frames_dir.iterdir()):
        existing.append(frames_dir)
    if existing:
        raise SynthError(f"{out_dir}: already holds {existing[0].name}; overwrite it or choose another folder")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def print_progress(done: int, total: int) -> None:
    print(f"drawn {done}/{total} frames", file=sys.stderr, flush=True)
