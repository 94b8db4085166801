"""Where the motion data lives and what is in it: the data root, catalogs, fixed splits (downloads: ``fetch.py``).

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
import os
import re
from dataclasses import dataclass
from pathlib import Path

from uptor_sim.errors import DataFormatError, DataNotFoundError, UptorSimError

__all__ = [
    "DATA_ENV",
    "FETCH_HINT",
    "SCHEMES",
    "CatalogEntry",
    "catalog",
    "configured_data_root",
    "data_root",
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
            f"Bandai folder {folder} not found; download the Bandai datasets with `uptor-sim data fetch bandai`"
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
