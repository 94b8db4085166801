"""The CMU downloader against a loopback HTTP server: layout, resume, checksums, skipping, errors."""

from __future__ import annotations

import hashlib
import json
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from uptor_sim.cli import main
from uptor_sim.errors import UptorSimError
from uptor_sim.motion.fetch import fetch, fetch_bandai
from uptor_sim.motion.sources import catalog

TRIALS = {(7, 1): "walk", (7, 2): "walk", (9, 1): "run", (9, 12): "navigate - walk forward, backward, sideways"}


def _bvh_text(subject: int, trial: int) -> bytes:
    """A small BVH file whose motion rows differ per trial (a few kB, so resumes cut through real content)."""
    rows = "\n".join(" ".join(f"{subject + trial + 0.01 * (f + c):.2f}" for c in range(9)) for f in range(60))
    header = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition"
    header += " Zrotation Yrotation Xrotation\n  JOINT Spine\n  {\n    OFFSET 0 5 0\n    CHANNELS 3 Zrotation"
    header += " Yrotation Xrotation\n    End Site\n    {\n      OFFSET 0 5 0\n    }\n  }\n}\n"
    return f"{header}MOTION\nFrames: 60\nFrame Time: .0083333\n{rows}\n".encode()


@dataclass
class Server:
    """A loopback server over ``folder`` that honours ``Range: bytes=N-`` and logs every request."""

    folder: Path
    url: str = ""
    honour_range: bool = True
    requests: list[tuple[str, str | None]] = field(default_factory=list)


def _serve(handler: type[BaseHTTPRequestHandler], state: Server) -> Iterator[Server]:
    """Serve ``handler`` on a free loopback port while the fixture's test runs; ``state.url`` is its address."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    state.url = f"http://127.0.0.1:{httpd.server_address[1]}"
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield state
    httpd.shutdown()
    httpd.server_close()
    thread.join()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    remote = tmp_path / "remote"
    for (subject, trial), _ in TRIALS.items():
        path = remote / f"{subject:03d}" / f"{subject:02d}_{trial:02d}.bvh"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(_bvh_text(subject, trial))
    index = "Subject #7 (walk)\n\n" + "".join(f"{s:02d}_{t:02d}\t{d}\n" for (s, t), d in TRIALS.items())
    (remote / "index.txt").write_text(index)
    state = Server(remote)

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            state.requests.append((self.path, self.headers.get("Range")))
            path = state.folder / self.path.lstrip("/")
            if not path.is_file():
                self.send_error(404, "Not Found")
                return
            body = path.read_bytes()
            start = int(self.headers.get("Range", "bytes=0-")[6:].rstrip("-")) if state.honour_range else 0
            if start >= len(body) and start:
                self.send_error(416, "Range Not Satisfiable")
                return
            self.send_response(206 if start else 200)
            if start:
                self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
            self.send_header("Content-Length", str(len(body) - start))
            self.end_headers()
            self.wfile.write(body[start:])

        def log_message(self, *args: object) -> None:
            pass

    yield from _serve(Handler, state)


def _local_index(root: Path, trials: dict[tuple[int, int], str]) -> None:
    (root / "cmu").mkdir(parents=True, exist_ok=True)
    rows = "".join(f'{s},{t},"{d}",120\n' for (s, t), d in trials.items())
    (root / "cmu" / "index.csv").write_text("subject,trial,description,fps\n" + rows)


def _bvh_requests(server: Server) -> list[tuple[str, str | None]]:
    return [r for r in server.requests if r[0].endswith(".bvh")]


def test_fetch_writes_the_layout_and_a_checksum_manifest(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    _local_index(root, TRIALS)
    paths = fetch("cmu", [7, 9], root=root, base_url=server.url, progress=False)
    names = ["07/07_01.bvh", "07/07_02.bvh", "09/09_01.bvh", "09/09_12.bvh"]
    assert paths == [root / "cmu" / "bvh" / n for n in names]
    for (subject, trial), path in zip(TRIALS, paths, strict=True):
        assert path.read_bytes() == _bvh_text(subject, trial)
    manifest = json.loads((root / "cmu" / "manifest.json").read_text())["files"]
    assert sorted(manifest) == [f"bvh/{n}" for n in names]
    record = manifest["bvh/09/09_12.bvh"]
    assert record["sha256"] == hashlib.sha256(_bvh_text(9, 12)).hexdigest()
    assert record["bytes"] == len(_bvh_text(9, 12)) and record["url"] == f"{server.url}/009/09_12.bvh"
    assert not list(root.rglob("*.part"))
    entries = catalog("cmu", root=root)
    assert [e.clip_id for e in entries] == ["cmu:07_01", "cmu:07_02", "cmu:09_01", "cmu:09_12"]


def test_rerun_skips_complete_files_and_replaces_changed_ones(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    _local_index(root, TRIALS)
    fetch("cmu", [7, 9], root=root, base_url=server.url, progress=False)
    server.requests.clear()
    fetch("cmu", [7, 9], root=root, base_url=server.url, progress=False)
    assert _bvh_requests(server) == []
    tampered = root / "cmu" / "bvh" / "07" / "07_02.bvh"
    tampered.write_bytes(b"HIERARCHY\ncorrupt")
    fetch("cmu", [7], root=root, base_url=server.url, progress=False)
    assert _bvh_requests(server) == [("/007/07_02.bvh", None)]
    assert tampered.read_bytes() == _bvh_text(7, 2)


def test_partial_download_is_resumed_with_a_range_request(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    _local_index(root, {(7, 1): "walk"})
    full = _bvh_text(7, 1)
    part = root / "cmu" / "bvh" / "07" / "07_01.bvh.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(full[: len(full) // 2])
    (path,) = fetch("cmu", [7], root=root, base_url=server.url, progress=False)
    assert _bvh_requests(server) == [("/007/07_01.bvh", f"bytes={len(full) // 2}-")]
    assert path.read_bytes() == full and not part.exists()
    manifest = json.loads((root / "cmu" / "manifest.json").read_text())["files"]
    assert manifest["bvh/07/07_01.bvh"]["sha256"] == hashlib.sha256(full).hexdigest()


@pytest.mark.parametrize("honour_range", [True, False])
def test_stale_or_unresumable_part_is_downloaded_again(tmp_path: Path, server: Server, honour_range: bool) -> None:
    root = tmp_path / "data"
    _local_index(root, {(7, 1): "walk"})
    full = _bvh_text(7, 1)
    part = root / "cmu" / "bvh" / "07" / "07_01.bvh.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(b"x" * (len(full) + 10) if honour_range else b"x" * 100)
    server.honour_range = honour_range
    (path,) = fetch("cmu", [7], root=root, base_url=server.url, progress=False)
    assert path.read_bytes() == full


def test_missing_remote_file_raises_naming_the_url(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    _local_index(root, {(7, 1): "walk", (7, 3): "walk"})
    with pytest.raises(UptorSimError, match=rf"{server.url}/007/07_03\.bvh: HTTP 404"):
        fetch("cmu", [7], root=root, base_url=server.url, progress=False)
    assert (root / "cmu" / "bvh" / "07" / "07_01.bvh").is_file()


def test_unknown_subject_and_source_are_refused(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    _local_index(root, TRIALS)
    with pytest.raises(UptorSimError, match=r"no trials listed for subject\(s\) \[8\]"):
        fetch("cmu", [7, 8], root=root, base_url=server.url, progress=False)
    with pytest.raises(UptorSimError, match=r"fetch\(\) takes 'cmu'"):
        fetch("bandai", [1], root=root, base_url=server.url, progress=False)


def test_without_index_csv_the_text_index_is_fetched(tmp_path: Path, server: Server) -> None:
    root = tmp_path / "data"
    template = server.url + "/{subject:03d}/{name}"
    paths = fetch("cmu", [9], root=root, base_url=template, index_url=f"{server.url}/index.txt", progress=False)
    assert [p.name for p in paths] == ["09_01.bvh", "09_12.bvh"]
    entries = catalog("cmu", root=root)
    assert [(e.clip_id, e.activity, e.fps) for e in entries] == [
        ("cmu:09_01", "run", None),
        ("cmu:09_12", "navigate", None),
    ]
    assert len(catalog("cmu", root=root, include_missing=True)) == len(TRIALS)


def test_cli_fetch(tmp_path: Path, server: Server, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "data"
    _local_index(root, TRIALS)
    argv = ["data", "fetch", "cmu", "--subjects", "7,9", "--root", str(root), "--base-url", server.url]
    assert main([*argv, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"4 CMU trials of subjects 7,9 in {root / 'cmu' / 'bvh'}" in out
    assert "manifest.json" in out and f"UPTOR_SIM_DATA={root}" in out
    assert main(["data", "fetch", "cmu", "--subjects", "7", "--root", str(root), "--base-url", server.url + "/x"]) == 0
    with pytest.raises(SystemExit):
        main(["data", "fetch", "cmu", "--subjects", "seven"])
    (root / "cmu" / "bvh" / "07" / "07_01.bvh").write_bytes(b"changed")
    assert main(["data", "fetch", "cmu", "--subjects", "7", "--root", str(root), "--base-url", server.url + "/x"]) == 2
    assert f"{server.url}/x/007/07_01.bvh: HTTP 404" in capsys.readouterr().err


# --- Bandai and the demo's data --------------------------------------------------------------------------

LICENCE = "Attribution-NonCommercial-NoDerivatives 4.0 International\n\n(the licence text)\n"
BANDAI_TEMPLATE = "/dataset/Bandai-Namco-Research-Motiondataset-{dataset}/{path}"


@pytest.fixture
def mirror() -> Iterator[Server]:
    """A loopback server that answers any ``.bvh`` path with a small BVH and any ``LICENSE`` with a licence."""
    state = Server(Path("/nonexistent"))

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            state.requests.append((self.path, self.headers.get("Range")))
            if self.path.endswith("/LICENSE"):
                body = LICENCE.encode()
            elif self.path.endswith(".bvh"):
                body = _bvh_text(len(self.path) % 7, len(self.path) % 11)
            else:
                self.send_error(404, "Not Found")
                return
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    yield from _serve(Handler, state)


def test_bandai_fetch_shows_each_licence_then_downloads_and_skips_on_rerun(tmp_path: Path, mirror: Server) -> None:
    root, shown = tmp_path / "data", []
    stems = ["dataset-1_walk_proud_001", "dataset-2_run_normal_011"]
    template = mirror.url + BANDAI_TEMPLATE
    paths = fetch_bandai(stems, root=root, base_url=template, progress=False, show_licence=shown.append)
    assert paths == [root / "bandai" / f"{s}.bvh" for s in stems] and all(p.is_file() for p in paths)
    assert [r[0] for r in mirror.requests] == [
        "/dataset/Bandai-Namco-Research-Motiondataset-1/LICENSE",
        "/dataset/Bandai-Namco-Research-Motiondataset-2/LICENSE",
        "/dataset/Bandai-Namco-Research-Motiondataset-1/data/dataset-1_walk_proud_001.bvh",
        "/dataset/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_run_normal_011.bvh",
    ]
    assert len(shown) == 2 and all("Attribution-NonCommercial-NoDerivatives 4.0 International" in s for s in shown)
    assert (root / "bandai" / "LICENSE-dataset-2").read_text() == LICENCE
    manifest = json.loads((root / "bandai" / "manifest.json").read_text())["files"]
    assert set(manifest) == {"LICENSE-dataset-1", "LICENSE-dataset-2", *(f"{s}.bvh" for s in stems)}
    assert [e.clip_id for e in catalog("bandai", root=root)] == [f"bandai:{s}" for s in stems]
    mirror.requests.clear()
    shown.clear()
    fetch_bandai(stems, root=root, base_url=template, progress=False, show_licence=shown.append)
    assert mirror.requests == [] and shown == []  # nothing to download: no request, no licence to show


def test_bandai_names_are_checked_and_the_list_is_shipped() -> None:
    from uptor_sim.errors import DataFormatError
    from uptor_sim.motion.fetch import bandai_files

    names = bandai_files()
    assert len(names) == 821 and "dataset-2_walk_normal_001" in names and "dataset-1_dash_proud_001" in names
    with pytest.raises(DataFormatError, match="not-a-bandai-name"):
        fetch_bandai(["not-a-bandai-name"], progress=False)


def test_offline_stops_with_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    closed = "http://127.0.0.1:9"  # the discard port: nothing listens on loopback
    argv = ["data", "fetch", "bandai", "--clips", "dataset-2_walk_normal_001", "--root", str(tmp_path)]
    assert main([*argv, "--base-url", closed + BANDAI_TEMPLATE, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot download" in err and "check the network connection" in err


def test_cli_fetch_demo_gets_what_the_demo_reads(
    tmp_path: Path, mirror: Server, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from uptor_sim.bench.closed_loop import load_suite
    from uptor_sim.motion.fetch import bandai_files
    from uptor_sim.motion.sources import split_of
    from uptor_sim.sim.scenario import load_scenario

    root = tmp_path / "data"
    _local_index(root, {(s, t): "walk" for s in (1, 2, 3, 5, 6, 7, 8, 9, 10) for t in range(1, 13)})
    monkeypatch.setattr("uptor_sim.cli.data.DEFAULT_CMU_URL", mirror.url + "/cmu/{subject:03d}/{name}")
    monkeypatch.setattr("uptor_sim.cli.data.DEFAULT_BANDAI_URL", mirror.url + BANDAI_TEMPLATE)
    assert main(["data", "fetch", "demo", "--root", str(root), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "licence 'Attribution-NonCommercial-NoDerivatives 4.0 International'" in out
    clips = {p.clip for e in load_suite("demo").scenarios for p in load_scenario(e.scenario).people}
    present = {e.clip_id for e in catalog("all", root=root)}
    assert clips <= present
    test_stems = {f"bandai:{s}" for s in bandai_files() if split_of(f"bandai:{s}") == "test"}
    assert test_stems <= present
    assert {e.subject for e in catalog("cmu", root=root) if e.split == "test"} >= {"02", "05", "08"}
    assert not (root / "cmu" / "bvh" / "01").exists()  # a subject the demo never reads
    assert not (root / "cmu" / "bvh" / "10").exists()  # a test subject outside the project's CMU subjects
    mirror.requests.clear()
    assert main(["data", "fetch", "demo", "--root", str(root), "--no-progress"]) == 0
    assert mirror.requests == []  # the second run finds everything in place
