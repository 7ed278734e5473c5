"""The frame checks on clean frames: how many are refused (the goal is none), and how close they come.

    python benchmarks/frame_checks.py [--synth 120] [--seed 11] [--quick]

Clean frames at the bundled camera's size (1920x1024): `siwnet synth` frames of every road
state, lighting and fog (drawn here, one frame per drive so that every frame has its own
conditions), the example frames, and scikit-image's bundled photographs resized to the
frame size; each written as JPEG at quality 40, 75 and 95 with 4:2:0 and 4:4:4 chroma,
progressive, with a restart marker after every MCU row, and as PNG. Every copy is decoded
as the runtime decodes it, in full and at 1/2 (DCT scaling), and run through the frame
checks. Prints the error count per encoding, the largest scan damage scores next to their
limits, the road view measures' range next to theirs, and the checks' time per frame.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.runtime import frame_checks, frames

REPO = Path(__file__).resolve().parent.parent
PHOTOS = (
    "astronaut",
    "brick",
    "camera",
    "cat",
    "chelsea",
    "clock",
    "coffee",
    "coins",
    "grass",
    "gravel",
    "horse",
    "hubble_deep_field",
    "immunohistochemistry",
    "moon",
    "page",
    "rocket",
    "text",
    "retina",
    "stereo_motorcycle",
    "lily",
    "skin",
    "eagle",
    "colorwheel",
)

_444 = [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
ENCODINGS = {
    "JPEG q40 4:2:0": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 40]),
    "JPEG q75 4:2:0": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 75]),
    "JPEG q95 4:2:0": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]),
    "JPEG q40 4:4:4": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 40, *_444]),
    "JPEG q75 4:4:4": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 75, *_444]),
    "JPEG q95 4:4:4": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95, *_444]),
    "JPEG q75 progressive": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 75, cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
    "JPEG q75 restart every MCU row": (
        ".jpg",
        [cv2.IMWRITE_JPEG_QUALITY, 75, cv2.IMWRITE_JPEG_RST_INTERVAL, 1920 // 16],
    ),
    "PNG": (".png", []),
}


def photographs(size: tuple[int, int]) -> list[np.ndarray]:
    """scikit-image's bundled photographs (those that need no download), BGR, resized to size (w, h)."""
    try:
        import skimage.data
    except ImportError:
        return []
    images = []
    for name in PHOTOS:
        try:
            image = np.asarray(getattr(skimage.data, name)())
        except Exception:  # not bundled with this version (it would be downloaded): left out
            continue
        if isinstance(image, tuple) or image.ndim not in (2, 3):
            image = np.asarray(image[0]) if isinstance(image, tuple) else image
        if image.dtype != np.uint8:
            image = cv2.normalize(image.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        elif image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_RGBA2BGR)
        else:
            image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        images.append(cv2.resize(image, size, interpolation=cv2.INTER_CUBIC))
    return images


def synth_frames(count: int, seed: int, folder: Path) -> list[np.ndarray]:
    from siwnet.synth.dataset import write_dataset

    calibration = load_calibration(DEFAULT_CAMERA)
    write_dataset(folder, count, seed, calibration, calibration_path=DEFAULT_CAMERA, workers=2, drive_frames=1)
    return [frames.decode_frame(path.read_bytes()) for path in sorted((folder / "frames").glob("*.jpg"))]


def clean_set(synth: int, seed: int, folder: Path) -> list[tuple[str, str, bytes]]:
    """(source, encoding, bytes) for every clean frame."""
    calibration = load_calibration(DEFAULT_CAMERA)
    size = (calibration.image_width, calibration.image_height)
    examples = [frames.decode_frame(p.read_bytes()) for p in sorted((REPO / "examples" / "frames").glob("*.jpg"))]
    sources = [("synth", f) for f in synth_frames(synth, seed, folder)] if synth else []
    sources += [("example", f) for f in examples] + [("photograph", f) for f in photographs(size)]
    out = []
    for source, image in sources:
        for encoding, (suffix, parameters) in ENCODINGS.items():
            ok, encoded = cv2.imencode(suffix, image, parameters)
            assert ok
            out.append((source, encoding, encoded.tobytes()))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth", type=int, default=120, help="synth frames to draw (default %(default)s)")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--quick", action="store_true", help="12 synth frames: checks the script")
    args = parser.parse_args()
    cv2.setNumThreads(2)
    calibration = load_calibration(DEFAULT_CAMERA)
    checks = frame_checks.FrameChecks(calibration)
    with tempfile.TemporaryDirectory() as folder:
        clean = clean_set(12 if args.quick else args.synth, args.seed, Path(folder) / "synth")
    errors: dict[str, list[str]] = {}
    counts: dict[str, int] = {}
    scores = {1: [], 2: []}
    sources = {1: [], 2: []}
    views = []
    seconds = []
    for source, encoding, data in clean:
        for reduction in (1, 2):
            frame = frames.decode_frame(data, reduction)
            counts[encoding] = counts.get(encoding, 0) + 1
            start = time.perf_counter()
            try:
                checks.check(frame, data)
            except frame_checks.UnusableFrameError as error:
                errors.setdefault(encoding, []).append(f"{source} 1/{reduction}: {error}")
            seconds.append(time.perf_counter() - start)
            plan = checks._plan(frame)
            views.append(frame_checks.road_view_measures(frame, plan.roi_samples))
            mcu = frame_checks.jpeg_mcu_size(data)
            if mcu is not None:
                k = calibration.image_width // frame.shape[1]
                rows = frame[: plan.last_row]
                scores[reduction].append(frame_checks.scan_damage_scores(rows, mcu[0] // k, mcu[1] // k))
                sources[reduction].append(f"{source} {encoding}")
    print(f"{len(clean)} clean frames ({len(clean) * 2} decodes: in full and at 1/2), bundled camera\n")
    print("| encoding | decodes | error rows |")
    print("| --- | ---: | ---: |")
    for encoding, count in counts.items():
        print(f"| {encoding} | {count} | {len(errors.get(encoding, []))} |")
    print(f"\nerror rows in all: {sum(len(v) for v in errors.values())}")
    for encoding, lines in errors.items():
        for line in lines[:5]:
            print(f"  {encoding}: {line}")
    names = ("luma", "chroma")
    print("\nlargest scan damage scores on clean frames (limit):")
    for reduction, values in scores.items():
        top = np.max(values, axis=0)
        where = [sources[reduction][i] for i in np.argmax(values, axis=0)]
        print(
            f"  decode 1/{reduction}: "
            + ", ".join(
                f"{n} {t:.2f} ({lim:g}; {w})"
                for n, t, lim, w in zip(names, top, frame_checks.SCAN_DAMAGE_LIMITS, where)
            )
        )
    measures = {key: [v[key] for v in views] for key in views[0]}
    print(
        "road view measures of the ROI on clean frames: "
        f"mean {min(measures['mean']):.1f} ... {max(measures['mean']):.1f} "
        f"(limits {frame_checks.DARK_MEAN:g}, {frame_checks.BRIGHT_MEAN:g}); "
        f"spread from {min(measures['spread']):.2f} (limit {frame_checks.MIN_SPREAD:g}); "
        f"clipped share up to {max(max(measures['dark']), max(measures['bright'])):.2f} "
        f"(limit {frame_checks.CLIPPED_SHARE:g})"
    )
    print(
        f"checks per frame: median {np.median(seconds) * 1000:.2f} ms, "
        f"p99 {np.percentile(seconds, 99) * 1000:.2f} ms "
        "(1 process; decode 1/1 and 1/2 together)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
