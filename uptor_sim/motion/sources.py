"""Where the motion data lives and what is in it: the data root, catalogs, fixed splits, a downloader.

The data root is ``$UPTOR_SIM_DATA`` or, when that is unset, the user cache folder
(``$XDG_CACHE_HOME/uptor_sim/data``, default ``~/.cache/uptor_sim/data``). Inside it
``cmu/index.csv`` and ``cmu/bvh/<subject>/<subject>_<trial>.bvh`` hold the CMU database
and ``bandai/dataset-<n>_<motion>_<style>_<take>.bvh`` the Bandai Namco datasets.

Every clip has one split per scheme, decided from its clip id alone (:func:`split_of`): by
subject and style (default), by trial, or by cross-validation fold; adding files never moves an
existing clip and no window of a test clip can reach training.
``docs/data.md`` documents the tagger, the split rule and the resulting lists.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import http.client
import json
import os
import re
import shutil
import urllib.error
import urllib.request
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from uptor_sim.errors import DataFormatError, DataNotFoundError, UptorSimError

__all__ = [
    "DATA_ENV",
    "DEFAULT_CMU_INDEX_URL",
    "DEFAULT_CMU_URL",
    "FETCH_HINT",
    "SCHEMES",
    "CatalogEntry",
    "catalog",
    "configured_data_root",
    "data_root",
    "fetch",
    "fold_of",
    "split_of",
    "tag_bandai",
    "tag_cmu",
]

DATA_ENV = "UPTOR_SIM_DATA"
FETCH_HINT = "uptor-sim data fetch cmu --subjects 7,9"
SOURCES = ("cmu", "bandai")
SPLITS = ("train", "val", "test")

# --- data root ------------------------------------------------------------------------------------


def configured_data_root() -> Path:
    """The data folder the settings point at (``$UPTOR_SIM_DATA``, else the user cache); may not exist yet."""
    configured = os.environ.get(DATA_ENV, "")
    if configured:
        return Path(configured).expanduser().resolve()
    cache = os.environ.get("XDG_CACHE_HOME", "") or Path.home() / ".cache"
    return Path(cache) / "uptor_sim" / "data"


def data_root() -> Path:
    """The existing data folder; raises :class:`DataNotFoundError` saying how to point at or fetch the data."""
    root = configured_data_root()
    if root.is_dir():
        return root
    configured = os.environ.get(DATA_ENV, "")
    if configured:
        raise DataNotFoundError(
            f"{DATA_ENV}={configured!r} is set but {root} is not a folder; point {DATA_ENV} at the data folder "
            f"or fetch data into it with `{FETCH_HINT} --root {root}`"
        )
    raise DataNotFoundError(
        f"no motion data: {DATA_ENV} is not set and the user data folder {root} does not exist; "
        f"set {DATA_ENV}=/path/to/data or run `{FETCH_HINT}`"
    )


def _root(root: str | Path | None) -> Path:
    if root is None:
        return data_root()
    path = Path(root).expanduser().resolve()
    if not path.is_dir():
        raise DataNotFoundError(
            f"data root {path} is not a folder; fetch data into it with `{FETCH_HINT} --root {path}`"
        )
    return path


# --- catalog entries --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CatalogEntry:
    """One clip of a source: identity, file, rate, activity tag and split."""

    clip_id: str
    source: str
    subject: str
    trial: str
    description: str
    path: Path
    fps: float | None
    activity: str
    locomotion: bool
    style: str
    split: str

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields (the path as a string)."""
        return {**dataclasses.asdict(self), "path": str(self.path)}


# --- CMU tagger ----------------------------------------------------------------------------------------

# Gaits that make a description's primary phrase locomotion, as (pattern, activity); the earliest match wins.
_GAITS: tuple[tuple[str, str], ...] = (
    (r"navigat", "navigate"),
    (r"walk", "walk"),
    (r"(?<!d)run", "run"),  # not "drunk"
    (r"jog", "jog"),
    (r"stride", "stride"),
    (r"march", "march"),
    (r"stroll", "stroll"),
    (r"sneak", "sneak"),
    (r"limp", "limp"),
    (r"wander", "wander"),
    (r"turn", "turn"),
    (r"veer", "veer"),
)
# Manoeuvres that name the activity of a locomotion trial in place of its gait, in order of precedence.
_MANOEUVRES: tuple[tuple[str, str], ...] = (
    (r"veer", "veer"),
    (r"turn", "turn"),
    (r"backward", "walk-back"),
    (r"sideway|sidestep", "walk-side"),
)
# Anything else the person does that rules a trial out of locomotion, wherever it appears in the description.
_EXCLUSIONS = re.compile(
    r"jump|hop|leap|bound|climb|danc|pirouett|dribbl|basketball|soccer|kick|punch|box|sword|fight|attack|"
    r"\bsit|squat|kneel|crawl|stair|ladder|ledge|stepstool|pick up|carry|lift|roll\b|dive|stretch|"
    r"balanc|stumbl|push|pull|wash|sweep|\bmop\b|drink|throw|catch|shake hands"
)
_PARENTHESES = re.compile(r"\([^)]*\)")


def tag_cmu(description: str) -> tuple[str, bool]:
    """``(activity, locomotion)`` of a CMU index description such as ``"navigate - walk forward, turn"``.

    A trial is locomotion when its primary phrase (the first item of its comma/semicolon list, after
    any ``"context - "`` prefix; a ``navigate`` context counts) names a gait, and nothing in the
    description names a non-locomotion action (jump, climb, dance, dribble, sit, carry, stairs, ...).
    Its activity is the first manoeuvre named (veer, turn, walk-back, walk-side), else the gait;
    ``navigate`` trials stay ``navigate``. Everything else is ``("other", False)``.
    """
    text = _PARENTHESES.sub("", description.lower()).strip()
    context, _, actions = text.rpartition(" - ")
    primary = re.split(r"[,;]", actions, maxsplit=1)[0]
    matches = ((re.search(pattern, primary), activity) for pattern, activity in _GAITS)
    hits = [(match.start(), activity) for match, activity in matches if match]
    if "navigat" in context:
        hits.insert(0, (-1, "navigate"))
    if not hits or _EXCLUSIONS.search(text):
        return "other", False
    gait = min(hits)[1]
    if gait == "navigate":
        return gait, True
    manoeuvre = next((activity for pattern, activity in _MANOEUVRES if re.search(pattern, actions)), None)
    return manoeuvre or gait, True


# --- Bandai names ------------------------------------------------------------------------------------

_BANDAI_NAME = re.compile(r"^(dataset-\d+)_([a-z0-9-]+)_([a-z0-9-]+)_(\d+)$")
_BANDAI_ACTIVITY = {
    "walk": "walk",
    "run": "run",
    "dash": "dash",
    "walk-back": "walk-back",
    "walk-left": "walk-side",
    "walk-right": "walk-side",
    "walk-turn-left": "turn",
    "walk-turn-right": "turn",
}
_BANDAI_FPS = 30.0


def _parse_bandai(stem: str, where: str) -> tuple[str, str, str, str]:
    """``(dataset, motion, style, take)`` from a Bandai file stem such as ``dataset-1_walk-left_happy_001``."""
    match = _BANDAI_NAME.match(stem)
    if match is None:
        raise DataFormatError(f"{where}: expected a Bandai name 'dataset-<n>_<motion>_<style>_<take>', found {stem!r}")
    dataset, motion, style, take = match.groups()
    return dataset, motion, style, take


def tag_bandai(motion: str) -> tuple[str, bool]:
    """``(activity, locomotion)`` of a Bandai motion name (``walk-left`` -> ``walk-side``; unknown -> other)."""
    activity = _BANDAI_ACTIVITY.get(motion)
    return (activity, True) if activity else ("other", False)


# --- splits ------------------------------------------------------------------------------------------

SPLIT_SALT = "uptor-sim-split-v1"
TEST_FRACTION = 0.2
SCHEMES = ("subjects", "trials", "fold0", "fold1", "fold2", "fold3", "fold4")
NUM_FOLDS = 5
# Bandai datasets that record each motion once per style: whole styles are held out, so every motion is tested.
_STYLE_HELD_OUT = frozenset({"dataset-1"})
# Fixed assignments of the trial split that the hash rule alone would not give; never edited once published.
_SPLIT_OVERRIDES = {
    "cmu:09_12": "test",  # the only shipped navigate trial (forward, backward, sideways): a test of its own
}
# Cross-validation folds of the people (CMU subjects) and styles (Bandai Dataset 2) the shipped data holds.
# Fold 0 is the subject split's test part and fold 1 its validation part; anything not listed here (other
# CMU subjects, other styles, Dataset 1's styles) takes fold floor(5 u) of its salted hash, which puts
# Dataset 1's trial-split test styles (u < 0.2) into fold 0 as well.
_CMU_SUBJECT_FOLDS = {"02": 0, "05": 0, "08": 0, "03": 1, "06": 1, "07": 2, "09": 3, "01": 4}
_BANDAI_STYLE_FOLDS = {"normal": 0, "youthful": 1, "active": 2, "feminine": 3, "masculine": 4}


def _unit_hash(key: str) -> float:
    """A uniform number in [0, 1) from a key, the same on every machine and run."""
    digest = hashlib.sha256(f"{SPLIT_SALT}:{key}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def _trial_split(clip_id: str) -> str:
    """The split by trial: 20 % of clips (of Bandai Dataset 1: of styles) by salted hash, ``train`` or ``test``."""
    if clip_id in _SPLIT_OVERRIDES:
        return _SPLIT_OVERRIDES[clip_id]
    source, _, name = clip_id.partition(":")
    key = clip_id
    if source == "bandai":
        dataset, _, style, _ = _parse_bandai(name, f"clip id {clip_id!r}")
        if dataset in _STYLE_HELD_OUT:
            key = f"bandai:{dataset}:{style}"
    return "test" if _unit_hash(key) < TEST_FRACTION else "train"


def fold_of(clip_id: str) -> int:
    """The cross-validation fold (0 .. 4) of a clip: of its CMU subject, or of its Bandai dataset and style."""
    source, _, name = clip_id.partition(":")
    if source == "bandai":
        dataset, _, style, _ = _parse_bandai(name, f"clip id {clip_id!r}")
        if dataset == "dataset-2" and style in _BANDAI_STYLE_FOLDS:
            return _BANDAI_STYLE_FOLDS[style]
        return int(NUM_FOLDS * _unit_hash(f"bandai:{dataset}:{style}"))
    subject = name.partition("_")[0]
    if source == "cmu" and subject in _CMU_SUBJECT_FOLDS:
        return _CMU_SUBJECT_FOLDS[subject]
    return int(NUM_FOLDS * _unit_hash(f"{source}-subject:{subject}"))


def split_of(clip_id: str, scheme: str = "subjects") -> str:
    """``"train"``, ``"val"`` or ``"test"`` for a clip id such as ``cmu:07_01`` under a split scheme.

    ``subjects`` (the default, equal to ``fold0``): people and styles never seen in training are tested;
    ``fold<k>``: fold k is test, fold k + 1 (mod 5) validation, the rest train; ``trials``: the split by
    trial (``train`` or ``test`` only), where the same people appear on both sides. docs/data.md lists them.
    """
    if scheme == "trials":
        return _trial_split(clip_id)
    if scheme not in SCHEMES:
        raise UptorSimError(f"split scheme: unknown name {scheme!r}; expected one of {', '.join(SCHEMES)}")
    held_out = 0 if scheme == "subjects" else int(scheme[len("fold") :])
    fold = fold_of(clip_id)
    if fold == held_out:
        return "test"
    return "val" if fold == (held_out + 1) % NUM_FOLDS else "train"


# --- catalogs ----------------------------------------------------------------------------------------


def _cmu_index(path: Path) -> list[tuple[int, int, str, float | None]]:
    """Rows ``(subject, trial, description, fps)`` of a CMU ``index.csv``."""
    if not path.is_file():
        raise DataNotFoundError(f"CMU index {path} not found; run `{FETCH_HINT}` or point {DATA_ENV} at the data")
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        missing = {"subject", "trial", "description", "fps"} - set(reader.fieldnames or ())
        if missing:
            raise DataFormatError(
                f"{path}: line 1: expected columns subject,trial,description,fps, missing {sorted(missing)}"
            )
        rows = []
        for row in reader:
            try:
                fps = float(row["fps"]) if row["fps"] else None
                rows.append((int(row["subject"]), int(row["trial"]), row["description"].strip(), fps))
            except (TypeError, ValueError):
                raise DataFormatError(
                    f"{path}: line {reader.line_num}: expected integer subject and trial and a numeric fps, "
                    f"found {row['subject']!r}, {row['trial']!r}, {row['fps']!r}"
                ) from None
    return rows


def _cmu_name(subject: int, trial: int) -> str:
    return f"{subject:02d}_{trial:02d}"


def _cmu_catalog(root: Path, include_missing: bool, scheme: str) -> list[CatalogEntry]:
    entries = []
    for subject, trial, description, fps in _cmu_index(root / "cmu" / "index.csv"):
        name = _cmu_name(subject, trial)
        path = root / "cmu" / "bvh" / f"{subject:02d}" / f"{name}.bvh"
        if not include_missing and not path.is_file():
            continue
        activity, locomotion = tag_cmu(description)
        clip_id = f"cmu:{name}"
        entries.append(
            CatalogEntry(
                clip_id, "cmu", f"{subject:02d}", name, description, path, fps, activity, locomotion, "",
                split_of(clip_id, scheme),
            )
        )  # fmt: skip
    return entries


def _bandai_catalog(root: Path, scheme: str) -> list[CatalogEntry]:
    folder = root / "bandai"
    if not folder.is_dir():
        raise DataNotFoundError(
            f"Bandai folder {folder} not found; the Bandai datasets are downloaded by hand from "
            "https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
        )
    entries = []
    for path in sorted(folder.glob("*.bvh")):
        dataset, motion, style, _ = _parse_bandai(path.stem, str(path))
        activity, locomotion = tag_bandai(motion)
        clip_id = f"bandai:{path.stem}"
        entries.append(
            CatalogEntry(
                clip_id, "bandai", dataset, path.stem, motion, path, _BANDAI_FPS, activity, locomotion, style,
                split_of(clip_id, scheme),
            )
        )  # fmt: skip
    return entries


def catalog(
    source: str = "all",
    *,
    locomotion_only: bool = False,
    split: str | None = None,
    scheme: str = "subjects",
    include_missing: bool = False,
    root: str | Path | None = None,
) -> list[CatalogEntry]:
    """The clips of ``source`` (``cmu``, ``bandai`` or ``all``) under the data root, sorted by clip id.

    CMU rows come from ``cmu/index.csv``; only trials whose BVH file exists are listed unless
    ``include_missing``. ``all`` covers the sources whose folder exists under the root; every entry's
    ``split`` is its split under ``scheme`` (:func:`split_of`); ``locomotion_only`` and ``split``
    (``train``, ``val`` or ``test``) filter the list.
    """
    if source not in (*SOURCES, "all"):
        raise UptorSimError(f"catalog: unknown source {source!r}; expected one of cmu, bandai, all")
    if scheme not in SCHEMES:
        raise UptorSimError(f"catalog: unknown split scheme {scheme!r}; expected one of {', '.join(SCHEMES)}")
    if (split is not None and split not in SPLITS) or (scheme == "trials" and split == "val"):
        expected = "train or test (scheme trials)" if scheme == "trials" else "train, val or test"
        raise UptorSimError(f"catalog: unknown split {split!r}; expected {expected}")
    base = _root(root)
    wanted = SOURCES if source == "all" else (source,)
    present = [s for s in wanted if source != "all" or (base / s).is_dir()]
    if not present:
        raise DataNotFoundError(f"data root {base} holds neither cmu/ nor bandai/; run `{FETCH_HINT}`")
    entries = [
        *(_cmu_catalog(base, include_missing, scheme) if "cmu" in present else ()),
        *(_bandai_catalog(base, scheme) if "bandai" in present else ()),
    ]
    return sorted(
        (e for e in entries if (e.locomotion or not locomotion_only) and split in (None, e.split)),
        key=lambda e: e.clip_id,
    )


# --- downloader --------------------------------------------------------------------------------------

# A public mirror of the cgspeed BVH conversion: ``data/<subject, 3 digits>/<subject>_<trial>.bvh``.
DEFAULT_CMU_URL = "https://raw.githubusercontent.com/una-dinosauria/cmu-mocap/master/data/{subject:03d}/{name}"
# The conversion's text index (``07_01<TAB>walk`` lines), used when the root has no ``cmu/index.csv``.
DEFAULT_CMU_INDEX_URL = "https://raw.githubusercontent.com/una-dinosauria/cmu-mocap/master/cmu-mocap-index-text.txt"
_INDEX_LINE = re.compile(r"^(\d+)_(\d+)\t(.*?)\s*$", re.MULTILINE)
_CHUNK_BYTES = 1 << 16


def _trial_url(base_url: str, subject: int, trial: int) -> str:
    """The URL of one trial: ``base_url`` is a template with ``{subject}``, ``{trial}``, ``{name}``, or a folder."""
    template = base_url if "{" in base_url else base_url.rstrip("/") + "/{subject:03d}/{name}"
    return template.format(subject=subject, trial=trial, name=f"{_cmu_name(subject, trial)}.bvh")


class _RangeNotSatisfiable(UptorSimError):
    """The server refuses to resume from the requested byte (HTTP 416)."""


def _open(url: str, timeout_s: float, offset: int = 0) -> http.client.HTTPResponse:
    """GET ``url`` from byte ``offset`` on; every HTTP or network failure raises an error naming the URL."""
    headers = {"Range": f"bytes={offset}-"} if offset else {}
    try:
        return urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout_s)
    except urllib.error.HTTPError as exc:
        exc.close()
        error = _RangeNotSatisfiable if exc.code == 416 and offset else UptorSimError
        raise error(f"fetch: {url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        raise UptorSimError(f"fetch: {url}: {getattr(exc, 'reason', exc)}") from None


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
        """Whether the file exists and still has the checksum recorded when it was written."""
        record = self.files.get(relative)
        target = self.path.parent / relative
        return record is not None and target.is_file() and _sha256(target) == record.get("sha256")

    def record(self, relative: str, url: str) -> None:
        target = self.path.parent / relative
        self.files[relative] = {"sha256": _sha256(target), "bytes": target.stat().st_size, "url": url}
        self.path.write_text(json.dumps({"files": dict(sorted(self.files.items()))}, indent=1) + "\n")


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

    Trials are those ``cmu/index.csv`` lists (fetched from ``index_url`` when absent). Each file is
    downloaded through a ``.part`` file that a re-run resumes with an HTTP Range request; its sha256
    goes into ``cmu/manifest.json``, and a re-run skips every file whose checksum still matches.
    """
    from tqdm import tqdm

    if source != "cmu":
        raise UptorSimError(f"fetch: unknown source {source!r}; only 'cmu' can be fetched (Bandai: by hand)")
    base = Path(root).expanduser().resolve() if root is not None else configured_data_root()
    cmu = base / "cmu"
    index = cmu / "index.csv"
    if not index.is_file():
        _write_index_from_text(index_url, index, timeout_s)
    wanted = sorted({int(s) for s in subjects})
    trials = [(s, t) for s, t, _, _ in _cmu_index(index) if s in wanted]
    listed = {s for s, _ in trials}
    if set(wanted) - listed:
        raise UptorSimError(f"fetch: {index}: no trials listed for subject(s) {sorted(set(wanted) - listed)}")
    manifest = _Manifest(cmu / "manifest.json")
    paths = []
    for subject, trial in tqdm(trials, desc="cmu", unit="file", disable=not progress):
        relative = f"bvh/{subject:02d}/{_cmu_name(subject, trial)}.bvh"
        if not manifest.is_complete(relative):
            url = _trial_url(base_url, subject, trial)
            _download(url, cmu / relative, timeout_s)
            manifest.record(relative, url)
        paths.append(cmu / relative)
    return paths
