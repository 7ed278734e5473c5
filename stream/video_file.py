"""Video files of other codecs than MJPEG (H.264, H.265, MPEG-4, ...), read through PyAV so that
a damaged frame never comes back as a picture.

FFmpeg conceals decode errors: a damaged slice comes out painted in from its neighbours, and
every frame predicted from it carries the damage on until the next key frame. Through
cv2.VideoCapture nothing tells the reader. PyAV (FFmpeg's own libraries) hands over each frame
with FFmpeg's flag for "decoded with errors" and raises on data it cannot decode, so here:

- a frame FFmpeg marks corrupt, a packet it fails to decode, or one it logs an error for while
  decoding it (what it then conceals), is an error record, and so is every frame after it up
  to the next intact key frame (they are predicted from the damage), in decode order and in
  display order, since B-frames come out in another order than they are decoded;
- a file that ends before the frame count in its header, or whose container breaks off, gets
  one error record saying it was cut short.

Decoding runs on the reading thread (no FFmpeg frame threads), which keeps each error flag
with its own frame. MJPEG files do not come here: their frames are JPEGs, which the runtime's
strict decoder reads itself (video_source.VideoSource). Needs the [video] extra (PyAV).
"""

from __future__ import annotations

from siwnet.runtime.frames import DEFAULT_MAX_PIXELS
from siwnet.stream.captured_frame import CapturedFrame, EndOfStreamError, SourceError

EXTRA = "pip install 'siwnet[video]'"


class CheckedVideoFile:
    """A video file's frames in order, each a decoded BGR image or the reason it is not one."""

    kind = "file"
    finite = True

    def __init__(self, path: str, codec: str):
        try:
            import av
        except ImportError:
            raise SourceError(
                f"{path}: {codec} video is read with PyAV, which tells damaged frames from intact ones "
                f"(OpenCV conceals them): {EXTRA}, or convert the file to MJPEG"
            ) from None
        self._av = av
        av.logging.set_level(av.logging.ERROR)  # FFmpeg's own messages, captured per packet below
        av.logging.set_skip_repeated(False)  # else a message like the one before is held back, uncaptured
        self.spec = path
        try:
            with av.logging.Capture():  # opening probes (decodes) the first frames: not the frames read
                self._container = av.open(path)
            self._stream = self._container.streams.video[0]
        except (av.error.FFmpegError, IndexError, OSError) as error:
            raise SourceError(f"{path}: cannot read the video file ({_reason(error)})") from None
        width, height = self._stream.codec_context.width, self._stream.codec_context.height
        if width * height > DEFAULT_MAX_PIXELS:
            self._container.close()
            raise SourceError(
                f"{path}: its frames are {width}x{height}, over the limit of {DEFAULT_MAX_PIXELS} "
                "pixels a frame may have; not a camera's video"
            )
        self._stream.codec_context.thread_type = "NONE"
        self.fps = float(self._stream.average_rate or 0.0)
        self._declared = int(self._stream.frames or 0)
        self._frames = self._decoded()

    def read(self) -> CapturedFrame:
        if self._frames is None:
            raise SourceError(f"{self.spec}: not open")
        try:
            return next(self._frames)
        except StopIteration:
            raise EndOfStreamError() from None

    def reconnect(self) -> None:
        raise SourceError(f"{self.spec}: a video file is not reopened")

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()
            self._frames = None
            self._container.close()

    def _decoded(self):
        av = self._av
        damaged = False  # in decode order: from a damaged packet up to the next key frame packet
        damaged_pts = set()  # frames come out in display order, later: their packets' pts
        showing_damage = False  # in display order: from a damaged frame up to the next key frame
        decoded, last_time = 0, None
        packets = self._container.demux(self._stream)
        while True:
            with av.logging.Capture() as log:
                try:
                    packet = next(packets)
                except StopIteration:
                    break
                except av.error.FFmpegError as error:
                    yield CapturedFrame(
                        error=f"the video file breaks off here ({_reason(error)}): it was cut "
                        "short or damaged; no later frame is read"
                    )
                    return
                if packet.is_keyframe:
                    damaged = False
                try:
                    frames = packet.decode()
                except av.error.FFmpegError as error:
                    damaged = True
                    yield CapturedFrame(
                        error=f"damaged video data: FFmpeg could not decode a packet ({_reason(error)})"
                    )
                    frames = []
            # FFmpeg logs what it conceals ("error while decoding MB ...") as it decodes that packet.
            if any(level <= av.logging.ERROR for level, _, _ in log):
                damaged = True
            if damaged:
                damaged_pts.add(packet.pts)
            for frame in frames:
                decoded += 1
                last_time = frame.time if frame.time is not None else last_time
                if frame.is_corrupt:
                    damaged = True
                if frame.key_frame:
                    showing_damage = False
                if frame.is_corrupt or (frame.pts in damaged_pts if frame.pts is not None else damaged):
                    showing_damage = True
                if showing_damage:
                    damaged_pts.discard(frame.pts)
                    yield CapturedFrame(
                        error="damaged video data: FFmpeg concealed errors in this frame or in the "
                        "frames it is predicted from (until the next key frame)",
                        position_s=frame.time,
                    )
                else:
                    yield CapturedFrame(image=frame.to_ndarray(format="bgr24"), position_s=frame.time)
        cut = self._cut_short(decoded, last_time)
        if cut:
            yield CapturedFrame(error=f"the video file ends {cut}: it was cut short")

    def _cut_short(self, decoded: int, last_time: float | None) -> str | None:
        """How the file falls short of what its header declares (frames, else duration), or None."""
        if self._declared:
            return (
                f"after {decoded} of the {self._declared} frames its header declares"
                if decoded < self._declared
                else None
            )
        duration = self._container.duration / 1e6 if self._container.duration else 0.0
        step = 1.0 / self.fps if self.fps > 0 else 0.1
        end = (last_time if last_time is not None else 0.0) + step
        if duration and end < duration - step / 2:
            return f"at {end:.2f} s of the {duration:.2f} s its header declares"
        return None


def _reason(error: BaseException) -> str:
    text = getattr(error, "strerror", None) or str(error) or type(error).__name__
    return " ".join(str(text).split())[:200]
