"""Where live frames come from: a watch folder, an MJPEG URL, or anything cv2.VideoCapture opens.

    source = open_source("http://127.0.0.1:8090/stream", read_timeout_s=1.0, settle_s=0.25)
    frame = source.read()   # a CapturedFrame, None when none is ready yet; EndOfStreamError at a file's end

open_source picks the kind from the argument; each kind is a module of its own:
- an existing folder: folder_source.FolderSource, new image files in arrival order, each taken
  only once it has stopped changing (a file being written is never read half-way);
- an http(s) URL that serves multipart/x-mixed-replace (MJPEG): mjpeg_source.MjpegSource reads
  the JPEG parts itself, so that each frame goes through the runtime's checked decoder (a corrupt
  part becomes an error record instead of a concealed picture) at the reduced scale the
  calibration allows, and a frame the model never takes is never decoded;
- anything else: video_source.VideoSource, cv2.VideoCapture on a video file, a V4L2 device
  (/dev/videoN or an index) or a URL that OpenCV's FFmpeg backend opens (rtsp, other http
  streams). An MJPEG file hands over its JPEG frames to the strict decoder; a file of any other
  codec is read through PyAV instead (video_file.CheckedVideoFile), which reports the frames
  FFmpeg conceals damage in.

A live source that fails raises SourceError (captured_frame); the capture thread then calls reconnect().
"""

from __future__ import annotations

import os
from pathlib import Path

# The names callers import from here; each kind lives in its own module.
from siwnet.stream.captured_frame import CapturedFrame, EndOfStreamError, SourceError, describe_error
from siwnet.stream.folder_source import FolderSource
from siwnet.stream.mjpeg_source import MjpegSource, NotMjpegError
from siwnet.stream.video_file import CheckedVideoFile
from siwnet.stream.video_source import VideoSource

__all__ = [
    "CapturedFrame",
    "EndOfStreamError",
    "FolderSource",
    "MjpegSource",
    "NotMjpegError",
    "Source",
    "SourceError",
    "VideoSource",
    "describe_error",
    "open_source",
]


Source = FolderSource | MjpegSource | VideoSource | CheckedVideoFile


def open_source(
    spec: str, read_timeout_s: float = 2.0, settle_s: float = 0.25, connect_timeout_s: float | None = None
) -> Source:
    """The source an argument names (see the module docstring); SourceError when it cannot be opened.

    connect_timeout_s bounds the first connection of an MJPEG URL, headers included (default:
    the MJPEG source's own limit); a caller with a deadline passes what is left of it.
    """
    if os.path.isdir(spec):
        return FolderSource(Path(spec), settle_s)
    if spec.lower().startswith(("http://", "https://")):
        try:
            return MjpegSource(spec, read_timeout_s, connect_timeout_s=connect_timeout_s)
        except NotMjpegError:
            pass
    source = VideoSource(spec, read_timeout_s)
    if source.kind == "file" and not source.jpeg_packets:
        source.close()
        return CheckedVideoFile(spec, source.codec)
    return source
