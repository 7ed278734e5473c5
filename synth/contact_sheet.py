"""A contact sheet of a synthetic data set: each frame beside its BEV, captioned with its
surface state, grip, lighting and occlusion (`python -m siwnet.commands.contact_sheet`)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.runtime.frames import decode_frame, read_frame_bytes
from siwnet.synth.dataset import CAMERA_FILE, METADATA_FILE

TILE_HEIGHT = 216


def caption(record: dict) -> str:
    state = record["road_state"]
    if record.get("track_state"):
        state += f", tracks {record['track_state']}"
    if record.get("patch_state") and record.get("patch_fraction", 0) > 0:
        state += f", {record['patch_state']} patches"
    text = f"{state} | grip {record['grip']:.2f} | {record['lighting']['kind']}"
    if record["occlusion"] > 0:
        text += f" | {record['occlusion']:.0%} hidden"
    return text


def contact_sheet(folder: Path, columns: int = 2) -> np.ndarray:
    calibration = load_calibration(folder / CAMERA_FILE)
    warp = BevWarp(calibration)
    records = [json.loads(line) for line in (folder / METADATA_FILE).read_text().splitlines() if line.strip()]
    tiles = []
    for record in records:
        frame = decode_frame(read_frame_bytes(folder / record["image"]))
        bev = cv2.resize(warp.warp(frame), (TILE_HEIGHT, TILE_HEIGHT), interpolation=cv2.INTER_AREA)
        width = round(frame.shape[1] * TILE_HEIGHT / frame.shape[0])
        small = cv2.resize(frame, (width, TILE_HEIGHT), interpolation=cv2.INTER_AREA)
        tile = np.hstack([small, np.full((TILE_HEIGHT, 4, 3), 255, np.uint8), bev])
        band = np.zeros((26, tile.shape[1], 3), np.uint8)
        cv2.putText(band, caption(record), (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(np.vstack([tile, band]))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    gap = np.full((tiles[0].shape[0], 6, 3), 255, np.uint8)
    rows = [
        np.hstack([part for tile in tiles[i : i + columns] for part in (tile, gap)][:-1])
        for i in range(0, len(tiles), columns)
    ]
    spacer = np.full((6, rows[0].shape[1], 3), 255, np.uint8)
    return np.vstack([part for row in rows for part in (row, spacer)][:-1])
