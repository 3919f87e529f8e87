"""Animated previews: GIF (Pillow) and MP4 (an ffmpeg binary, H.264), the ``preview`` extra.

:func:`open_writer` returns a writer for the suffix of the output (``.gif`` or ``.mp4``) that takes
(height, width, 3) uint8 images one by one. It writes a private file ``<output>.tmp-<pid>-<n><suffix>``
in the output's folder and renames it onto the output when the last frame is in, so an interrupted or
failed preview leaves the output as it was (the CLI's empty reservation) and a private file that the
next preview of that name removes. PNG stays in :mod:`warpsph.io.preview` without any dependency.

- GIF: each frame gets its own 256-colour palette (median cut, Floyd-Steinberg dithering), loops
  forever; the frame delay is 1/fps rounded to GIF's 10 ms steps. Pillow merges consecutive frames
  that are exactly equal into one longer frame.
- MP4: raw RGB frames piped to ffmpeg (``imageio-ffmpeg``'s bundled binary, else ``ffmpeg`` on the
  PATH), libx264, yuv420p, CRF 20; an odd width or height is padded by one pixel (H.264 needs even).
"""
from __future__ import annotations

import itertools
import os
import pathlib
import shutil
import subprocess

import numpy as np

from ..errors import OutputError

ANIMATION_SUFFIXES = (".gif", ".mp4")
_INSTALL = 'pip install "warpsph[preview]"'
_seq = itertools.count()


def _pillow(path):
    try:
        from PIL import Image
    except ImportError:
        raise OutputError(path, "--output", f"a GIF needs Pillow: {_INSTALL}") from None
    return Image


def ffmpeg_executable(path="output.mp4") -> str:
    """The ffmpeg binary: imageio-ffmpeg's (its wheel carries one), else `ffmpeg` on the PATH; OutputError if neither."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        exe = shutil.which("ffmpeg")
        if exe:
            return exe
    raise OutputError(path, "--output", f"an MP4 needs ffmpeg (imageio-ffmpeg): {_INSTALL}")


def check_writer(path) -> None:
    """OutputError now (before anything is rendered) when `path`'s format cannot be written here."""
    suffix = pathlib.Path(path).suffix.lower()
    if suffix == ".gif":
        _pillow(path)
    elif suffix == ".mp4":
        ffmpeg_executable(path)
    else:
        raise OutputError(path, "--output", "an animation must end in .gif or .mp4")


class _Writer:
    """Frames go to a private file beside `path`, renamed onto `path` when the writer closes cleanly."""

    def __init__(self, path, fps: float):
        self.path = pathlib.Path(path)
        self.fps = float(fps)
        self.count = 0
        self.tmp = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}-{next(_seq)}{self.path.suffix}")

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        try:
            if kind is None:
                if self.count == 0:
                    raise OutputError(self.path, "--frames", "no frames to write")
                self._finish()
                os.replace(self.tmp, self.path)
            else:
                self._abort()
        finally:
            if self.tmp.exists():
                self.tmp.unlink()
        return False

    def append(self, image: np.ndarray) -> None:
        """Add one (height, width, 3) uint8 frame."""
        self._append(np.ascontiguousarray(image, dtype=np.uint8))
        self.count += 1

    def _abort(self):
        pass


class GifWriter(_Writer):
    """An animated GIF (Pillow), palette per frame, looping."""

    def __init__(self, path, fps):
        super().__init__(path, fps)
        self._image = _pillow(path)
        self._frames = []

    def _append(self, image):
        Image = self._image
        self._frames.append(Image.fromarray(image, "RGB").quantize(256, method=Image.Quantize.MEDIANCUT))

    def _finish(self):
        delay = max(10, int(round(100.0 / self.fps)) * 10)  # ms, in GIF's centiseconds
        first, rest = self._frames[0], self._frames[1:]
        first.save(self.tmp, format="GIF", save_all=True, append_images=rest, duration=delay, loop=0)


class Mp4Writer(_Writer):
    """An H.264 MP4 written by an ffmpeg process fed raw RGB frames on its stdin."""

    def __init__(self, path, fps):
        super().__init__(path, fps)
        self._exe = ffmpeg_executable(path)
        self._proc = None
        self._size = None

    def _start(self, width, height):
        cmd = [self._exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{width}x{height}", "-r", f"{self.fps:g}", "-i", "-", "-an",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
               "-crf", "20", "-movflags", "+faststart", "-f", "mp4", str(self.tmp)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self._size = (height, width)

    def _append(self, image):
        h, w = image.shape[:2]
        if self._proc is None:
            self._start(w, h)
        if (h, w) != self._size:
            raise ValueError(f"frame of {w} x {h} pixels in a {self._size[1]} x {self._size[0]} video")
        try:
            self._proc.stdin.write(image.tobytes())
        except BrokenPipeError:
            self._finish()

    def _finish(self):
        _, err = self._proc.communicate()
        if self._proc.returncode != 0:
            last = (err.decode(errors="replace").strip().splitlines() or ["no message"])[-1]
            raise OutputError(self.path, "--output", f"ffmpeg failed ({self._proc.returncode}): {last}")

    def _abort(self):
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.communicate()


def open_writer(path, fps: float) -> _Writer:
    """A GIF or MP4 writer for `path` (by its suffix) at `fps` frames per second; use it in a `with`."""
    suffix = pathlib.Path(path).suffix.lower()
    if suffix == ".gif":
        return GifWriter(path, fps)
    if suffix == ".mp4":
        return Mp4Writer(path, fps)
    raise OutputError(path, "--output", "an animation must end in .gif or .mp4")
