"""Downloads of the motion data into the data root: CMU trials and the Bandai Namco datasets.

CMU BVH trials come from a public mirror of the cgspeed conversion; the Bandai Namco Research Motion
Datasets from their own public GitHub repository, pinned to one commit, with their licence fetched
beside them and shown. Every file goes through ``<name>.part`` (a re-run resumes it with an HTTP Range
request) and its sha256 into the source's ``manifest.json`` (a re-run skips files whose checksum still
matches). Every network failure is one :class:`~uptor_sim.errors.UptorSimError` naming the URL.
``docs/data.md`` documents the layout and the commands.
"""

from __future__ import annotations

import csv
import hashlib
import http.client
import importlib.resources
import json
import re
import shutil
import urllib.error
import urllib.request
from collections.abc import Callable, Iterable
from pathlib import Path

from uptor_sim.errors import DataFormatError, UptorSimError
from uptor_sim.motion.sources import DATA_ENV, _cmu_index, _cmu_name, _parse_bandai, configured_data_root
from uptor_sim.progress import progress as progress_bar

__all__ = [
    "BANDAI_COMMIT",
    "CMU_SUBJECTS",
    "DEFAULT_BANDAI_URL",
    "DEFAULT_CMU_INDEX_URL",
    "DEFAULT_CMU_URL",
    "bandai_files",
    "fetch",
    "fetch_bandai",
]

# A public mirror of the cgspeed BVH conversion: ``data/<subject, 3 digits>/<subject>_<trial>.bvh``.
DEFAULT_CMU_URL = "https://raw.githubusercontent.com/una-dinosauria/cmu-mocap/master/data/{subject:03d}/{name}"
# The conversion's text index (``07_01<TAB>walk`` lines), used when the root has no ``cmu/index.csv``.
DEFAULT_CMU_INDEX_URL = "https://raw.githubusercontent.com/una-dinosauria/cmu-mocap/master/cmu-mocap-index-text.txt"
# The Bandai datasets' repository at a fixed commit, so that a file and its checksum never change under a run.
BANDAI_COMMIT = "3c23012e5022a736046171553a27a592735122c9"
DEFAULT_BANDAI_URL = (
    "https://raw.githubusercontent.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset/"
    f"{BANDAI_COMMIT}/dataset/Bandai-Namco-Research-Motiondataset-{{dataset}}/{{path}}"
)
# The CMU subjects the project's data holds (98 trials; docs/data.md): what the splits were fixed on.
CMU_SUBJECTS = (1, 2, 3, 5, 6, 7, 8, 9)
_INDEX_LINE = re.compile(r"^(\d+)_(\d+)\t(.*?)\s*$", re.MULTILINE)
_CHUNK_BYTES = 1 << 16


class _RangeNotSatisfiable(UptorSimError):
    """The server refuses to resume from the requested byte (HTTP 416)."""


def _open(url: str, timeout_s: float, offset: int = 0) -> http.client.HTTPResponse:
    """GET ``url`` from byte ``offset`` on; every HTTP or network failure raises one error naming the URL."""
    headers = {"Range": f"bytes={offset}-"} if offset else {}
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout_s)
    except urllib.error.HTTPError as exc:
        exc.close()
        error = _RangeNotSatisfiable if exc.code == 416 and offset else UptorSimError
        raise error(f"fetch: {url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        raise UptorSimError(
            f"fetch: cannot download {url} ({getattr(exc, 'reason', exc)}): check the network connection, "
            f"or point {DATA_ENV} at a folder that already holds the data"
        ) from None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _download(url: str, target: Path, timeout_s: float) -> None:
    """Fetch ``url`` into ``target`` through ``target.part``, resuming a partial file with an HTTP Range request."""
    part = target.with_name(target.name + ".part")
    offset = part.stat().st_size if part.is_file() else 0
    try:
        response = _open(url, timeout_s, offset)
    except _RangeNotSatisfiable:  # the part is stale or as long as the file already: start again
        part.unlink()
        offset, response = 0, _open(url, timeout_s)
    with response:
        resumed = response.status == 206
        if resumed and not response.headers.get("Content-Range", "").startswith(f"bytes {offset}-"):
            raise UptorSimError(
                f"fetch: {url}: asked for bytes {offset}- but the server sent {response.headers['Content-Range']!r}"
            )
        start = offset if resumed else 0
        length = response.headers.get("Content-Length")
        expected = None if length is None else start + int(length)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            with part.open("ab" if resumed else "wb") as handle:
                shutil.copyfileobj(response, handle, _CHUNK_BYTES)
        except (OSError, http.client.HTTPException) as exc:
            raise UptorSimError(f"fetch: {url}: transfer interrupted ({exc}); run again to resume") from None
    received = part.stat().st_size
    if expected is not None and received != expected:
        raise UptorSimError(f"fetch: {url}: received {received} of {expected} bytes; run again to resume")
    part.replace(target)


class _Manifest:
    """``manifest.json``: the sha256, size and URL of every file the downloader wrote, keyed by relative path."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.files: dict[str, dict[str, object]] = {}
        if path.is_file():
            try:
                self.files = dict(json.loads(path.read_text())["files"])
            except (ValueError, KeyError, TypeError) as exc:
                raise DataFormatError(f"{path}: expected a JSON object with key 'files' ({exc})") from None

    def is_complete(self, relative: str) -> bool:
        """Whether the file is there: with the checksum recorded when it was written, or placed by hand."""
        record = self.files.get(relative)
        target = self.path.parent / relative
        if record is None:
            return target.is_file()  # not the downloader's: a file copied in by hand is kept as it is
        return target.is_file() and _sha256(target) == record.get("sha256")

    def record(self, relative: str, url: str) -> None:
        target = self.path.parent / relative
        self.files[relative] = {"sha256": _sha256(target), "bytes": target.stat().st_size, "url": url}
        self.path.write_text(json.dumps({"files": dict(sorted(self.files.items()))}, indent=1) + "\n")


def _fetch_files(folder: Path, files: list[tuple[str, str]], desc: str, show: bool, timeout_s: float) -> list[Path]:
    """Download each ``(relative path, url)`` under ``folder`` that is not complete yet; returns every path."""
    manifest = _Manifest(folder / "manifest.json")
    missing = [(relative, url) for relative, url in files if not manifest.is_complete(relative)]
    for relative, url in progress_bar(missing, desc=desc, unit="file", enabled=show and bool(missing)):
        _download(url, folder / relative, timeout_s)
        manifest.record(relative, url)
    return [folder / relative for relative, _ in files]


def _base(root: str | Path | None) -> Path:
    return Path(root).expanduser().resolve() if root is not None else configured_data_root()


# --- CMU ------------------------------------------------------------------------------------------------


def _trial_url(base_url: str, subject: int, trial: int) -> str:
    """The URL of one trial: ``base_url`` is a template with ``{subject}``, ``{trial}``, ``{name}``, or a folder."""
    template = base_url if "{" in base_url else base_url.rstrip("/") + "/{subject:03d}/{name}"
    return template.format(subject=subject, trial=trial, name=f"{_cmu_name(subject, trial)}.bvh")


def _write_index_from_text(url: str, target: Path, timeout_s: float) -> None:
    """Build ``cmu/index.csv`` from the conversion's text index (its fps column left empty: the text has none)."""
    with _open(url, timeout_s) as response:
        text = response.read().decode("utf-8", errors="replace")
    rows = [(int(s), int(t), d) for s, t, d in _INDEX_LINE.findall(text)]
    if not rows:
        raise DataFormatError(f"fetch: {url}: expected lines '<subject>_<trial><TAB><description>', found none")
    target.parent.mkdir(parents=True, exist_ok=True)
    with target.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["subject", "trial", "description", "fps"])
        writer.writerows((s, t, d, "") for s, t, d in rows)


def cmu_index_rows(
    root: str | Path | None = None, *, index_url: str = DEFAULT_CMU_INDEX_URL, timeout_s: float = 60.0
) -> list[tuple[int, int, str, float | None]]:
    """The rows of ``<root>/cmu/index.csv``, fetching the conversion's text index first when there is none."""
    index = _base(root) / "cmu" / "index.csv"
    if not index.is_file():
        _write_index_from_text(index_url, index, timeout_s)
    return _cmu_index(index)


def fetch(
    source: str = "cmu",
    subjects: Iterable[int] = (7, 9),
    *,
    root: str | Path | None = None,
    base_url: str = DEFAULT_CMU_URL,
    index_url: str = DEFAULT_CMU_INDEX_URL,
    progress: bool = True,
    timeout_s: float = 60.0,
) -> list[Path]:
    """Download the BVH trials of CMU ``subjects`` into ``<root>/cmu/bvh`` and return their paths.

    Trials are those ``cmu/index.csv`` lists (fetched from ``index_url`` when absent). The Bandai
    datasets have their own function, :func:`fetch_bandai`.
    """
    if source != "cmu":
        raise UptorSimError(f"fetch: unknown source {source!r}; fetch() takes 'cmu' (Bandai: fetch_bandai)")
    base = _base(root)
    wanted = sorted({int(s) for s in subjects})
    trials = [(s, t) for s, t, _, _ in cmu_index_rows(base, index_url=index_url, timeout_s=timeout_s) if s in wanted]
    listed = {s for s, _ in trials}
    if set(wanted) - listed:
        raise UptorSimError(f"fetch: {base / 'cmu' / 'index.csv'}: no trials listed for subject(s) "
                            f"{sorted(set(wanted) - listed)}")  # fmt: skip
    files = [(f"bvh/{s:02d}/{_cmu_name(s, t)}.bvh", _trial_url(base_url, s, t)) for s, t in trials]
    return _fetch_files(base / "cmu", files, "cmu", progress, timeout_s)


# --- Bandai ------------------------------------------------------------------------------------------------


def bandai_files() -> list[str]:
    """The Bandai file stems the project uses (``dataset-2_walk_normal_001``, ...), shipped with the package."""
    text = importlib.resources.files("uptor_sim.motion").joinpath("bandai_files.txt").read_text(encoding="utf-8")
    return [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


def _bandai_url(base_url: str, dataset: str, path: str) -> str:
    """``base_url`` is a template with ``{dataset}`` (1 or 2) and ``{path}`` (``data/<name>.bvh`` or ``LICENSE``)."""
    return base_url.format(dataset=dataset.removeprefix("dataset-"), path=path)


def _licence_notice(path: Path, dataset: str) -> str:
    """One line naming a dataset's licence as its own LICENSE file states it (its first non-empty line)."""
    lines = [line.strip() for line in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    title = next((line for line in lines if line), "(empty licence file)")
    return (
        f"Bandai Namco Research Motion Dataset {dataset.removeprefix('dataset-')}: licence {title!r}; full text {path}"
    )


def fetch_bandai(
    names: Iterable[str] | None = None,
    *,
    root: str | Path | None = None,
    base_url: str = DEFAULT_BANDAI_URL,
    progress: bool = True,
    timeout_s: float = 60.0,
    show_licence: Callable[[str], None] = print,
) -> list[Path]:
    """Download Bandai BVH files (stems; default :func:`bandai_files`) into ``<root>/bandai`` and return their paths.

    When anything is to be downloaded, each dataset's ``LICENSE`` comes first, into ``bandai/LICENSE-dataset-<n>``,
    and its licence goes to ``show_licence`` before any clip: nobody takes the data without seeing its terms.
    """
    stems = sorted(dict.fromkeys(bandai_files() if names is None else names))
    datasets = {stem: _parse_bandai(stem, "fetch_bandai")[0] for stem in stems}
    folder = _base(root) / "bandai"
    clips = [(f"{stem}.bvh", _bandai_url(base_url, datasets[stem], f"data/{stem}.bvh")) for stem in stems]
    manifest = _Manifest(folder / "manifest.json")
    if not all(manifest.is_complete(relative) for relative, _ in clips):  # something to download: terms first
        for dataset in sorted(set(datasets.values())):
            licence = [(f"LICENSE-{dataset}", _bandai_url(base_url, dataset, "LICENSE"))]
            (path,) = _fetch_files(folder, licence, "", False, timeout_s)
            show_licence(_licence_notice(path, dataset))
    return _fetch_files(folder, clips, "bandai", progress, timeout_s)
