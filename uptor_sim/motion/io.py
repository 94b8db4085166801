"""`load_clip`: one entry point for every motion format, with an ``.npz`` cache of parsed clips.

The reader is picked by the file's suffix (``.bvh``, ``.amc``, ``.npy`` for DARKO, ``.npz`` for
a saved clip). A cached clip is keyed by the file's absolute path, size, modification time, the
load options and the loader version, so an edited file or a changed option is parsed again.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import tempfile
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.errors import DataFormatError, DataNotFoundError
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.skeletons import Skeleton, get_skeleton, registered_skeletons

__all__ = ["cache_dir", "load_clip", "load_clip_npz", "save_clip_npz"]

LOADER_VERSION = 1


def cache_dir() -> Path:
    """Where parsed clips are cached: ``UPTOR_SIM_CACHE``, else ``$XDG_CACHE_HOME/uptor_sim`` or ``~/.cache``."""
    explicit = os.environ.get("UPTOR_SIM_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "uptor_sim"


_READERS: dict[str, str] = {
    ".bvh": "uptor_sim.motion.bvh:load_bvh",
    ".amc": "uptor_sim.motion.io:_load_amc",
    ".npy": "uptor_sim.motion.darko:load_darko",
    ".npz": "uptor_sim.motion.io:load_clip_npz",
}


def _reader(suffix: str) -> Callable[..., MotionClip]:
    """The reader function for a suffix, imported on first use."""
    module, _, name = _READERS[suffix].partition(":")
    return getattr(importlib.import_module(module), name)


def _load_amc(path: Path, *, asf: str | os.PathLike[str] | None = None, **options: Any) -> MotionClip:
    """Read an AMC file with its ASF skeleton: ``asf=`` or, by default, ``<subject>.asf`` beside it."""
    from uptor_sim.motion.asf_amc import load_amc, load_asf

    if asf is None:
        candidates = [path.with_name(f"{path.stem.split('_')[0]}.asf"), *sorted(path.parent.glob("*.asf"))]
        asf = next((c for c in candidates if c.is_file()), None)
        if asf is None:
            raise DataNotFoundError(f"{path}: no ASF skeleton beside it; pass asf=PATH")
    return load_amc(path, load_asf(asf), **options)


def load_clip(path: str | os.PathLike[str], *, cache: bool = True, **options: Any) -> MotionClip:
    """Read a motion file of any supported format into a :class:`MotionClip` (metres, z up).

    ``options`` go to the format's reader (e.g. ``units_m``, ``drop_tpose`` for BVH, ``asf`` for AMC).
    With ``cache`` the parsed clip is stored as ``.npz`` and later loads of the same file read that.
    """
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise DataFormatError(f"{path}: unknown motion format {suffix!r}; expected one of {', '.join(_READERS)}")
    read = _reader(suffix)
    if suffix == ".npz" or not cache:
        return read(path, **options)
    cached = _cache_path(path, options)
    if cached.is_file():
        try:
            return load_clip_npz(cached)
        except DataFormatError:  # empty, truncated or corrupt: parse the file again and replace the entry
            with contextlib.suppress(OSError):
                cached.unlink()
    clip = read(path, **options)
    try:
        _write_atomically(cached, clip)
    except OSError as exc:  # an unwritable cache costs speed, never the load
        warnings.warn(f"{cached.parent}: clip cache not written ({exc.strerror or exc})", stacklevel=2)
    return clip


def _cache_path(path: Path, options: dict[str, Any]) -> Path:
    stat = path.stat()
    key = json.dumps(
        [str(path.resolve()), stat.st_size, stat.st_mtime_ns, sorted(options.items()), LOADER_VERSION], default=str
    )
    return cache_dir() / "clips" / f"{path.stem}-{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


def _write_atomically(target: Path, clip: MotionClip) -> None:
    """Write the cache entry through a temporary file so that a crash never leaves half a file."""
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=".tmp.npz")
    os.close(handle)  # a name unique to this call: threads and processes never share one
    partial = Path(name)
    try:
        save_clip_npz(clip, partial)
        partial.replace(target)
    finally:
        partial.unlink(missing_ok=True)


def save_clip_npz(clip: MotionClip, path: str | os.PathLike[str]) -> Path:
    """Store a clip losslessly as an uncompressed ``.npz`` (arrays, skeleton and meta)."""
    path = Path(path)
    meta = {
        "skeleton": clip.skeleton.name,
        "names": list(clip.skeleton.names),
        "parents": list(clip.skeleton.parents),
        "meta": {f: getattr(clip.meta, f) for f in ClipMeta.__dataclass_fields__},
    }
    with path.open("wb") as fh:
        np.savez(fh, joints=clip.joints, timestamps=clip.timestamps, valid=clip.valid, info=json.dumps(meta))
    return path


def load_clip_npz(path: str | os.PathLike[str]) -> MotionClip:
    """Read a clip written by :func:`save_clip_npz`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            joints, timestamps, valid = data["joints"], data["timestamps"], data["valid"]
            info = json.loads(str(data["info"]))
        skeleton = _skeleton(info["skeleton"], tuple(info["names"]), tuple(info["parents"]))
        meta = ClipMeta(**info["meta"])
        return MotionClip(joints=joints, timestamps=timestamps, valid=valid, skeleton=skeleton, meta=meta)
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile, zlib.error) as exc:
        raise DataFormatError(f"{path}: not a saved clip ({type(exc).__name__}: {exc})") from None


def _skeleton(name: str, names: tuple[str, ...], parents: tuple[int, ...]) -> Skeleton:
    """The registered skeleton when it matches, else a new one with the stored topology."""
    if name in registered_skeletons():
        known = get_skeleton(name)
        if known.names == names and known.parents == parents:
            return known
    return Skeleton(name, names, parents)
