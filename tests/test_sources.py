"""Data root, catalogs, the CMU/Bandai tagger and the fixed train/test splits."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import pytest

from uptor_sim.errors import DataFormatError, DataNotFoundError, UptorSimError
from uptor_sim.motion.sources import FETCH_HINT, catalog, data_root, fold_of, split_of, tag_bandai, tag_cmu

DOCS = Path(__file__).resolve().parents[1] / "docs" / "data.md"
D1_STYLES = (
    "active", "angry", "childish", "chimpira", "feminine", "giant", "happy", "masculinity", "musical", "normal",
    "not-confident", "old", "proud", "sad", "tired",
)  # fmt: skip

# The locomotion trials among the 98 shipped CMU files, as the data README states them.
README_LOCOMOTION = {
    *(f"cmu:02_{t:02d}" for t in range(1, 4)),
    *(f"cmu:03_{t:02d}" for t in range(1, 5)),
    "cmu:05_01",
    "cmu:06_01",
    *(f"cmu:07_{t:02d}" for t in range(1, 13)),
    *(f"cmu:08_{t:02d}" for t in range(1, 12)),
    *(f"cmu:09_{t:02d}" for t in range(1, 13)),
}


def _write_root(root: Path, rows: list[tuple[int, int, str]], files: list[str], bandai: tuple[str, ...] = ()) -> Path:
    """A synthetic data root: ``cmu/index.csv`` with ``rows`` and empty BVH files for ``files`` (``07_01``...)."""
    (root / "cmu").mkdir(parents=True)
    lines = ["subject,trial,description,fps", *(f'{s},{t},"{d}",120' for s, t, d in rows)]
    (root / "cmu" / "index.csv").write_text("\n".join(lines) + "\n")
    for name in files:
        path = root / "cmu" / "bvh" / name[:2] / f"{name}.bvh"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("HIERARCHY\n")
    for stem in bandai:
        (root / "bandai").mkdir(exist_ok=True)
        (root / "bandai" / f"{stem}.bvh").write_text("HIERARCHY\n")
    return root


# --- data root -----------------------------------------------------------------------------------


def test_data_root_follows_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UPTOR_SIM_DATA", str(tmp_path))
    assert data_root() == tmp_path.resolve()


def test_data_root_set_but_missing_names_the_variable_and_the_fetch_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    missing = tmp_path / "nowhere"
    monkeypatch.setenv("UPTOR_SIM_DATA", str(missing))
    with pytest.raises(DataNotFoundError) as info:
        data_root()
    message = str(info.value)
    assert "UPTOR_SIM_DATA" in message and str(missing) in message and FETCH_HINT in message


def test_data_root_defaults_to_the_user_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UPTOR_SIM_DATA", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    with pytest.raises(DataNotFoundError, match=re.escape(FETCH_HINT)) as info:
        data_root()
    assert "UPTOR_SIM_DATA" in str(info.value)
    (tmp_path / "uptor_sim" / "data").mkdir(parents=True)
    assert data_root() == tmp_path / "uptor_sim" / "data"


# --- tagger ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("description", "expected"),
    [
        ("walk", ("walk", True)),
        ("slow walk/stride", ("walk", True)),
        ("walk, exaggerated stride", ("walk", True)),
        ("run/jog", ("run", True)),
        ("JogStop", ("jog", True)),
        ("Drunk Walk", ("walk", True)),
        ("walk on uneven terrain", ("walk", True)),
        ("navigate - walk forward, backward, sideways", ("navigate", True)),
        ("navigate - walk forward, turn", ("navigate", True)),
        ("walk, veer left", ("veer", True)),
        ("run/jog, 90-degree right turn", ("turn", True)),
        ("Walk Backwards", ("walk-back", True)),
        ("Walk Sideways", ("walk-side", True)),
        ("marching", ("march", True)),
        ("synchronized walk (2 subjects - subject A)", ("walk", True)),
        ("playground - forward jumps, turn around", ("other", False)),
        ("basketball - forward dribble, 90-degree left turns", ("other", False)),
        ("dance - sideways arabesque, turn step, folding arms", ("other", False)),
        ("walk jump", ("other", False)),
        ("walk and pick up box", ("other", False)),
        ("walk up and down stairs", ("other", False)),
        ("climb, step over, jump over, navigate around stepstool", ("other", False)),
        ("conversation - explain with hand gestures, walk (2 subjects - subject A)", ("other", False)),
        ("punch/strike", ("other", False)),
        ("", ("other", False)),
    ],
)
def test_tag_cmu(description: str, expected: tuple[str, bool]) -> None:
    assert tag_cmu(description) == expected


def test_tag_bandai() -> None:
    assert tag_bandai("walk-left") == ("walk-side", True)
    assert tag_bandai("walk-turn-right") == ("turn", True)
    assert tag_bandai("dash") == ("dash", True)
    assert tag_bandai("punch") == ("other", False)


# --- catalogs on a synthetic root --------------------------------------------------------------------


def test_catalog_lists_existing_files_unless_asked_for_missing(tmp_path: Path) -> None:
    rows = [(7, 1, "walk"), (7, 2, "jump"), (9, 1, "run")]
    root = _write_root(tmp_path, rows, ["07_01", "07_02"])
    entries = catalog("cmu", root=root)
    assert [e.clip_id for e in entries] == ["cmu:07_01", "cmu:07_02"]
    walk = entries[0]
    assert (walk.source, walk.subject, walk.trial, walk.description) == ("cmu", "07", "07_01", "walk")
    assert (walk.activity, walk.locomotion, walk.fps, walk.style) == ("walk", True, 120.0, "")
    assert walk.path == root / "cmu" / "bvh" / "07" / "07_01.bvh" and walk.path.is_absolute()
    assert [e.clip_id for e in catalog("cmu", root=root, locomotion_only=True)] == ["cmu:07_01"]
    everything = catalog("cmu", root=root, include_missing=True)
    assert [e.clip_id for e in everything] == ["cmu:07_01", "cmu:07_02", "cmu:09_01"]
    assert not everything[2].path.exists()


def test_catalog_all_covers_the_sources_present(tmp_path: Path) -> None:
    root = _write_root(tmp_path, [(7, 1, "walk")], ["07_01"], bandai=("dataset-1_walk-left_not-confident_001",))
    entries = catalog("all", root=root)
    assert [e.clip_id for e in entries] == ["bandai:dataset-1_walk-left_not-confident_001", "cmu:07_01"]
    bandai = entries[0]
    assert (bandai.subject, bandai.description, bandai.style, bandai.activity) == (
        "dataset-1", "walk-left", "not-confident", "walk-side",
    )  # fmt: skip


def test_new_files_do_not_move_existing_clips(tmp_path: Path) -> None:
    rows = [(7, t, "walk") for t in range(1, 30)]
    root = _write_root(tmp_path, rows, [f"07_{t:02d}" for t in range(1, 10)])
    before = {e.clip_id: e.split for e in catalog("cmu", root=root)}
    for t in range(10, 30):
        (root / "cmu" / "bvh" / "07" / f"07_{t:02d}.bvh").write_text("HIERARCHY\n")
    after = {e.clip_id: e.split for e in catalog("cmu", root=root)}
    assert {k: after[k] for k in before} == before and len(after) == 29


def test_catalog_bad_input(tmp_path: Path) -> None:
    root = _write_root(tmp_path / "a", [(7, 1, "walk")], ["07_01"])
    (root / "cmu" / "index.csv").write_text('subject,trial,description,fps\n7,1,walk,120\nseven,2,"walk",120\n')
    with pytest.raises(DataFormatError, match=r"index\.csv: line 3: .*'seven'"):
        catalog("cmu", root=root)
    (root / "cmu" / "index.csv").write_text("subject,description\n7,walk\n")
    with pytest.raises(DataFormatError, match=r"line 1: expected columns .*missing \['fps', 'trial'\]"):
        catalog("cmu", root=root)
    odd = _write_root(tmp_path / "b", [], [], bandai=("walk_normal",))
    with pytest.raises(DataFormatError, match=r"walk_normal\.bvh: expected a Bandai name"):
        catalog("bandai", root=odd)
    with pytest.raises(UptorSimError, match="unknown source 'mocap'"):
        catalog("mocap", root=root)
    with pytest.raises(UptorSimError, match="unknown split 'dev'"):
        catalog("cmu", root=root, split="dev")
    with pytest.raises(UptorSimError, match=r"unknown split 'val'; expected train or test \(scheme trials\)"):
        catalog("cmu", root=root, split="val", scheme="trials")
    with pytest.raises(UptorSimError, match="unknown split scheme 'people'"):
        catalog("cmu", root=root, scheme="people")
    with pytest.raises(DataNotFoundError, match=r"data root .* is not a folder"):
        catalog("cmu", root=tmp_path / "nowhere")
    with pytest.raises(DataNotFoundError, match="Bandai folder"):
        catalog("bandai", root=root)


# --- splits ------------------------------------------------------------------------------------------


def test_trial_split_is_deterministic_and_pinned() -> None:
    ids = [f"cmu:{s:02d}_{t:02d}" for s in range(1, 40) for t in range(1, 30)]
    assert [split_of(i, "trials") for i in ids] == [split_of(i, "trials") for i in ids]
    # Published assignments: a change here moves clips between splits and invalidates reported results.
    assert split_of("cmu:07_05", "trials") == "test" and split_of("cmu:07_01", "trials") == "train"
    assert split_of("cmu:09_12", "trials") == "test" and split_of("cmu:09_01", "trials") == "train"
    assert split_of("bandai:dataset-1_dash_giant_001", "trials") == "test"
    assert split_of("bandai:dataset-1_dash_normal_001", "trials") == "train"
    test_fraction = sum(split_of(i, "trials") == "test" for i in ids) / len(ids)
    assert 0.15 < test_fraction < 0.25


def test_subject_split_is_the_fixed_one() -> None:
    expected = {"02": "test", "05": "test", "08": "test", "03": "val", "06": "val", "01": "train", "07": "train"}
    for subject, split in {**expected, "09": "train"}.items():
        assert {split_of(f"cmu:{subject}_{t:02d}") for t in range(1, 20)} == {split}, subject
    d2 = {"normal": "test", "youthful": "val", "active": "train", "feminine": "train", "masculine": "train"}
    for style, split in d2.items():
        assert split_of(f"bandai:dataset-2_walk_{style}_001") == split_of(f"bandai:dataset-2_run_{style}_017") == split
    d1 = {s: split_of(f"bandai:dataset-1_walk_{s}_001") for s in D1_STYLES}
    assert {s for s, split in d1.items() if split == "test"} == {"active", "giant", "proud"}  # the trial split's
    assert {s for s, split in d1.items() if split == "val"} == {"feminine", "sad"}
    assert split_of("cmu:07_01") == split_of("cmu:07_01", "subjects") == split_of("cmu:07_01", "fold0")
    with pytest.raises(UptorSimError, match="unknown name 'people'"):
        split_of("cmu:07_01", "people")


def test_folds_hold_out_each_group_once() -> None:
    ids = [f"cmu:{s}_01" for s in ("01", "02", "03", "05", "06", "07", "08", "09", "12", "40")]
    ids += [f"bandai:dataset-2_walk_{s}_001" for s in ("normal", "youthful", "active", "feminine", "masculine")]
    ids += [f"bandai:dataset-1_walk_{s}_001" for s in D1_STYLES]
    for clip_id in ids:
        splits = [split_of(clip_id, f"fold{k}") for k in range(5)]
        assert splits.count("test") == 1 and splits.count("val") == 1, (clip_id, splits)
        assert splits.index("test") == fold_of(clip_id)
    d2_styles = ("normal", "youthful", "active", "feminine", "masculine")
    assert {fold_of(f"bandai:dataset-2_run_{s}_003") for s in d2_styles} == {0, 1, 2, 3, 4}


def test_bandai_dataset1_holds_out_whole_styles() -> None:
    for style in ("active", "giant", "happy", "not-confident"):
        for scheme in ("trials", "subjects", "fold2"):
            splits = {split_of(f"bandai:dataset-1_{motion}_{style}_001", scheme) for motion in ("walk", "run", "dash")}
            assert len(splits) == 1, (style, scheme)


@pytest.mark.data
def test_shipped_cmu_locomotion_set_is_the_readme_set(data_root: Path) -> None:
    entries = catalog("cmu", root=data_root)
    assert len(entries) == 98
    assert {e.clip_id for e in entries if e.locomotion} == README_LOCOMOTION
    assert {e.clip_id for e in catalog("cmu", root=data_root, locomotion_only=True)} == README_LOCOMOTION
    activities = {e.clip_id: e.activity for e in entries if e.locomotion}
    assert activities["cmu:09_12"] == "navigate" and activities["cmu:09_01"] == "run"
    assert activities["cmu:02_03"] == "run" and activities["cmu:08_07"] == "walk"


@pytest.mark.data
def test_shipped_bandai_catalog(data_root: Path) -> None:
    entries = catalog("bandai", root=data_root)
    assert len(entries) == len(list((data_root / "bandai").glob("*.bvh"))) > 200
    assert all(e.locomotion and e.fps == 30.0 and e.path.is_file() for e in entries)
    motions = {e.description for e in entries}
    assert motions == {
        "walk", "run", "dash", "walk-back", "walk-left", "walk-right", "walk-turn-left", "walk-turn-right",
    }  # fmt: skip
    assert len({e.style for e in entries if e.subject == "dataset-1"}) == 15


@pytest.mark.data
def test_splits_are_disjoint_and_cover_every_activity(data_root: Path) -> None:
    everything = catalog("all", root=data_root, scheme="trials")
    train = {e.clip_id for e in catalog("all", root=data_root, split="train", scheme="trials")}
    test = {e.clip_id for e in catalog("all", root=data_root, split="test", scheme="trials")}
    assert not train & test and train | test == {e.clip_id for e in everything}
    by_activity: dict[tuple[str, str], set[str]] = defaultdict(set)
    by_group: dict[str, set[str]] = defaultdict(set)
    for e in everything:
        if e.locomotion:
            by_activity[(e.source, e.activity)].add(e.split)
            group = f"bandai {e.description}" if e.source == "bandai" else f"cmu {e.subject} {e.activity}"
            by_group[group].add(e.split)
    assert {"walk", "run", "navigate"} <= {a for s, a in by_activity if s == "cmu"}
    assert all("test" in splits for splits in by_activity.values()), by_activity
    assert all(by_activity[k] == {"train", "test"} for k in by_activity if k != ("cmu", "navigate")), by_activity
    both = ["cmu 07 walk", "cmu 08 walk", "cmu 09 run", *(g for g in by_group if g.startswith("bandai"))]
    assert len(both) == 3 + 8 and all(by_group[g] == {"train", "test"} for g in both), by_group


@pytest.mark.data
def test_subject_split_separates_people(data_root: Path) -> None:
    entries = catalog("all", root=data_root, locomotion_only=True)
    people: dict[str, set[str]] = defaultdict(set)
    for e in entries:
        people[f"cmu {e.subject}" if e.source == "cmu" else f"{e.subject} {e.style}"].add(e.split)
    assert all(len(splits) == 1 for splits in people.values()), people
    for source in ("cmu", "bandai"):
        assert {e.split for e in entries if e.source == source} == {"train", "val", "test"}, source
    motions = {
        split: {e.description for e in entries if e.source == "bandai" and e.split == split}
        for split in ("val", "test")
    }
    assert motions["val"] == motions["test"] and len(motions["test"]) == 8


def _docs_tables(text: str) -> dict[str, dict[tuple[str, str], list[int]]]:
    """The per-activity count tables of docs/data.md, by scheme."""
    tables = {}
    for scheme, body in re.findall(r"^### Clips per activity, scheme (\w+)\n\n(.*?)\n\n", text, re.S | re.M):
        rows = [line.strip("|").split("|") for line in body.splitlines()[2:]]
        tables[scheme] = {(r[0].strip(), r[1].strip()): [int(c) for c in r[2:]] for r in rows}
    return tables


@pytest.mark.data
def test_docs_list_the_splits_as_computed(data_root: Path) -> None:
    text = DOCS.read_text()
    sections = re.findall(r"^#### (\w+): (cmu) (train|val|test) \(\d+\)\n\n(.*?)\n\n", text, re.S | re.M)
    listed = {(scheme, split): set(re.findall(r"`(cmu:[\w-]+)`", body)) for scheme, _, split, body in sections}
    assert set(listed) == {
        ("trials", "train"),
        ("trials", "test"),
        *(("subjects", s) for s in ("train", "val", "test")),
    }
    for (scheme, split), ids in listed.items():
        assert ids == {e.clip_id for e in catalog("cmu", root=data_root, split=split, scheme=scheme)}, (scheme, split)
    tables = _docs_tables(text)
    assert set(tables) == {"trials", "subjects"}
    for scheme, table in tables.items():
        counts: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])
        for e in catalog("all", root=data_root, scheme=scheme):
            activity = e.activity if e.locomotion else "other (not locomotion)"
            counts[(e.source, activity)][("train", "val", "test").index(e.split)] += 1
        assert table == dict(counts), scheme
