"""cv2.VideoCapture as a frame source: a V4L2 device (/dev/videoN or an index), a URL for OpenCV's
FFmpeg backend (rtsp, other http streams) or a video file.

An MJPEG file hands over its JPEG frames undecoded, for the runtime's strict decoder; open_source
gives a file of any other codec to video_file.CheckedVideoFile instead.
"""

from __future__ import annotations

import os
import sys

import cv2

from siwnet.stream.captured_frame import CapturedFrame, EndOfStreamError, SourceError


class VideoSource:
    """cv2.VideoCapture: a video file, a V4L2 device or a URL for OpenCV's FFmpeg backend."""

    def __init__(self, spec: str, read_timeout_s: float):
        self.spec = spec
        self.read_timeout_s = read_timeout_s
        self._capture = None
        if spec.isdigit() or spec.startswith("/dev/"):
            self.kind = "camera"
        elif "://" in spec:
            self.kind = "url"
        elif os.path.isfile(spec):
            self.kind = "file"
        else:
            raise SourceError(f"{spec}: no such file, folder, device or URL")
        self.finite = self.kind == "file"
        self.jpeg_packets, self._read = False, 0
        self.codec = ""
        self._open()
        self._declared = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.fps = self._capture.get(cv2.CAP_PROP_FPS) or 0.0

    def _open(self) -> None:
        timeout_ms = int(self.read_timeout_s * 1000)
        if self.kind == "camera":
            target = int(self.spec) if self.spec.isdigit() else self.spec
            backend = cv2.CAP_V4L2 if sys.platform.startswith("linux") else cv2.CAP_ANY
            capture = cv2.VideoCapture(target, backend)
            # The driver's queue would hand out old frames first: keep one.
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        elif self.kind == "url":
            capture = cv2.VideoCapture(
                self.spec,
                cv2.CAP_FFMPEG,
                [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms],
            )
        else:
            capture = cv2.VideoCapture(self.spec)
            fourcc = int(capture.get(cv2.CAP_PROP_FOURCC)) if capture.isOpened() else 0
            self.codec = fourcc.to_bytes(4, "little").decode("ascii", "replace").strip("\x00 ").upper() or "unknown"
            # FFmpeg conceals damage without saying so: an MJPEG file's frames come out as their JPEG
            # bytes instead, for the runtime's strict decoder and frame checks (other codecs: PyAV).
            self.jpeg_packets = self.codec == "MJPG" and bool(capture.set(cv2.CAP_PROP_FORMAT, -1))
        if not capture.isOpened():
            capture.release()
            what = {"camera": "camera device", "url": "stream", "file": "video file"}[self.kind]
            raise SourceError(f"cannot open the {what} {self.spec} (OpenCV could not open it)")
        self._capture = capture

    def reconnect(self) -> None:
        self.close()
        self._open()

    def read(self) -> CapturedFrame:
        if self._capture is None:
            raise SourceError(f"{self.spec}: not open")
        ok, image = self._capture.read()
        if not ok or image is None:
            if self.finite and self.jpeg_packets and 0 <= self._read < self._declared:
                self._read = -1  # said once, then the end
                return CapturedFrame(
                    error="the video file ends before its last frames (it has fewer than its "
                    "header says): it was cut short"
                )
            if self.finite:
                raise EndOfStreamError()
            raise SourceError(f"{self.spec}: no frame (the stream ended, stalled or the camera went away)")
        position = self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if self.finite else None
        if self.jpeg_packets:
            self._read += self._read >= 0
            return CapturedFrame(data=image.tobytes(), position_s=position)
        return CapturedFrame(image=image, position_s=position)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
