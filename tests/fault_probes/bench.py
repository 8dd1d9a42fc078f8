"""Damaged benchmarks and inputs of ``cgb build``: each is one line naming the file and field, or found by
``cgb verify``; a run never starts on a benchmark that changed since it was built."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from tests.fault_probes._kit import (
    built_bench,
    cli,
    edit_json,
    garble_same_size,
    memory_dir,
    one_line,
    run_args,
    tiny_bench,
)

# -- memory folders: preflight counts ------------------------------------------------


def index_lists_fewer_frames(tmp_path: Path) -> None:
    """index.json lists 3 of a memory folder's frames: cgb run stops before any sample, naming index.json."""
    bench = built_bench(tmp_path)
    index = memory_dir(bench) / "index.json"
    ids = json.loads(index.read_text())["frame_ids"]
    edit_json(index, frame_ids=ids[:3], count=3)
    one_line(cli(*run_args(bench, tmp_path / "run")), str(index), "lists 3 frames, but the folder holds "
             f"{len(ids)}")
    assert not (tmp_path / "run" / "results.sqlite").exists(), "a run started"


def index_lists_a_missing_frame(tmp_path: Path) -> None:
    """index.json lists a frame whose depth image was deleted: cgb run stops, naming the missing file."""
    bench = built_bench(tmp_path)
    gone = sorted(memory_dir(bench).glob("frame-*.depth.png"))[5]
    gone.unlink()
    one_line(cli(*run_args(bench, tmp_path / "run")), "index.json: field 'frame_ids' lists frame", str(gone),
             "does not exist")


# -- digests: cgb verify, and the cheap check at a run's start ---------------------------


def _verify_lines(bench: Path, code: int = 1) -> list[str]:
    r = cli("verify", bench)
    assert r.exception is None and "Traceback" not in r.stderr, r.stderr
    assert r.code == code, f"cgb verify exit {r.code}, not {code}: {r.stdout[-300:]}"
    return r.stdout.splitlines()


def garbled_thumbnail_stack_same_size(tmp_path: Path) -> None:
    """A thumbnail stack garbled in place (same size, still a valid array): cgb verify names it, exit 1."""
    bench = built_bench(tmp_path)
    stack = memory_dir(bench) / "thumbs.depth.npy"
    garble_same_size(stack)
    rel = stack.relative_to(bench).as_posix()
    lines = _verify_lines(bench)
    assert len(lines) == 1 and lines[0].startswith(f"changed {rel}: same size"), lines


def garbled_frame_same_size(tmp_path: Path) -> None:
    """A colour frame garbled in place (same size): cgb verify names it, exit 1."""
    bench = built_bench(tmp_path)
    frame = sorted(memory_dir(bench).glob("frame-*.color.jpg"))[7]
    garble_same_size(frame, at=0.7, n=8)
    lines = _verify_lines(bench)
    assert lines == [ln for ln in lines if ln.startswith(f"changed {frame.relative_to(bench).as_posix()}")] \
        and len(lines) == 1, lines


def missing_and_extra_memory_files(tmp_path: Path) -> None:
    """A deleted instance image and a stray file in a memory folder: one verify line each, exit 1."""
    bench = built_bench(tmp_path)
    mem = memory_dir(bench)
    gone = sorted(mem.glob("frame-*.instance.png"))[2]
    gone.unlink()
    (mem / "frame-999999.pose.txt").write_text("1 0 0 0\n")
    rel = mem.relative_to(bench).as_posix()
    lines = _verify_lines(bench)
    assert sorted(ln.split(":")[0] for ln in lines) == sorted(
        [f"extra {rel}/frame-999999.pose.txt", f"missing {rel}/{gone.name}"]), lines


def edited_digests_file(tmp_path: Path) -> None:
    """digests.json edited to match a damaged frame: verify and cgb run both refuse, naming digests.json."""
    bench = built_bench(tmp_path)
    d = json.loads((bench / "digests.json").read_text())
    name = [k for k in d["files"] if k.endswith(".color.jpg")][3]  # not the first, which preflight opens
    (bench / name).write_bytes(b"not a jpeg")
    d["files"][name] = [10, "0" * 64]
    (bench / "digests.json").write_text(json.dumps(d))
    lines = _verify_lines(bench)
    assert len(lines) == 1 and "digests.json: changed since the build" in lines[0], lines
    one_line(cli(*run_args(bench, tmp_path / "run")), "digests.json")


def run_on_a_frame_of_another_size(tmp_path: Path) -> None:
    """A memory frame replaced by one of another size after the build: cgb run refuses (cheap check)."""
    bench = built_bench(tmp_path)
    frame = sorted(memory_dir(bench).glob("frame-*.pose.txt"))[0]
    frame.write_text(frame.read_text() + "\n")
    one_line(cli(*run_args(bench, tmp_path / "run")), str(frame), "when built", "cgb verify")


def run_on_edited_samples_same_size(tmp_path: Path) -> None:
    """samples.jsonl edited in place (a target box digit changed, same size): cgb run refuses."""
    bench = built_bench(tmp_path)
    path = bench / "samples.jsonl"
    text = path.read_text()
    i = text.index('"gt_box": [') + len('"gt_box": [') + 1
    while not text[i].isdigit():
        i += 1
    path.write_text(text[:i] + str((int(text[i]) + 1) % 10) + text[i + 1:])
    one_line(cli(*run_args(bench, tmp_path / "run")), "samples.jsonl: changed since the build")


def benchmark_without_digests(tmp_path: Path) -> None:
    """A benchmark built before digests: it still has an identity that says what it covers; verify exit 2."""
    from cgb.run.provenance import bench_identity

    bench = tiny_bench(tmp_path)
    ident = bench_identity(bench)
    assert ident.covers == "legacy" and len(ident.hash) == 12 and "manifest.json and samples.jsonl" in ident.note
    one_line(cli("verify", bench), "no field 'digests'", "built before cgb recorded file digests")


def rebuild_keeps_identity(tmp_path: Path) -> None:
    """A resumed build of the same settings changes no byte: the identity stays and verify passes."""
    from cgb.run.provenance import bench_hash

    bench = built_bench(tmp_path, copy_root=True)
    before = bench_hash(bench)
    r = cli("build", tmp_path / "root", "--out", bench, "--samples", 4, "--seed", 5, "--memory-size", "64x48", "-q")
    assert r.code == 0, r.stderr[-300:]
    assert bench_hash(bench) == before, "the identity changed on a no-op rebuild"
    _verify_lines(bench, code=0)


# -- empty inputs -------------------------------------------------------------------


def empty_samples_file(tmp_path: Path) -> None:
    """An empty samples.jsonl: cgb run exits 2 with one line (not "0 run", exit 0)."""
    bench = tiny_bench(tmp_path)
    (bench / "samples.jsonl").write_text("")
    one_line(cli(*run_args(bench, tmp_path / "run")), "samples.jsonl: no samples")


def _queries(tmp_path: Path, rows: list[dict[str, str]], header: list[str]) -> Path:
    path = tmp_path / "q.csv"
    with path.open("w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    return path


def _sample_rows(bench: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((bench / "samples.csv").open(encoding="utf-8")))


def _build_queries(tmp_path: Path, queries: Path, out: Path) -> object:
    return cli("build", tmp_path / "root", "--out", out, "--queries", queries, "--seed", 5, "--memory-size", "64x48",
               "--samples", 4, "-q")


def header_only_queries(tmp_path: Path) -> None:
    """A --queries file with a header and no rows: cgb build exits 2 with one line, writes nothing."""
    bench = built_bench(tmp_path)
    queries = _queries(tmp_path, [], list(_sample_rows(bench)[0]))
    one_line(_build_queries(tmp_path, queries, tmp_path / "new"), str(queries), "no query rows")
    assert not (tmp_path / "new" / "manifest.json").exists()


def _hostile_anchor_ids(tmp_path: Path, literal: str, *needles: str) -> None:
    bench = built_bench(tmp_path)
    row = {**_sample_rows(bench)[0], "anchor_ids": literal}
    queries = _queries(tmp_path, [row], list(row))
    one_line(_build_queries(tmp_path, queries, tmp_path / "new"), "field 'anchor_ids'", *needles)


def huge_anchor_ids_literal(tmp_path: Path) -> None:
    """--queries with a 60 KB anchor_ids literal (MemoryError from ast.literal_eval): one line, exit 2."""
    _hostile_anchor_ids(tmp_path, "[" + "[1, " * 15_000 + "]" * 15_000 + "]", "characters (at most")


def nested_anchor_ids_literal(tmp_path: Path) -> None:
    """--queries with anchor_ids "1+1+...+1" (RecursionError in ast.literal_eval): one line, exit 2."""
    _hostile_anchor_ids(tmp_path, "[" + "1+" * 6000 + "1]", "not a flat list")


def formula_cells_in_samples_csv(tmp_path: Path) -> None:
    """A query utterance starting with =HYPERLINK(: samples.csv quotes it ('=...), samples.jsonl keeps it."""
    bench = built_bench(tmp_path)
    rows = _sample_rows(bench)
    evil = '=HYPERLINK("http://example.com","click") ' + rows[0]["utterance"]
    rows[0]["utterance"] = evil
    queries = _queries(tmp_path, rows, list(rows[0]))
    r = cli("build", tmp_path / "root", "--out", bench, "--queries", queries, "--seed", 5, "--memory-size", "64x48",
            "--samples", 4, "--overwrite", "-q")
    assert r.code == 0, r.stderr[-400:]
    cells = [row["utterance"] for row in _sample_rows(bench)]
    assert cells[0] == "'" + evil, cells[0]
    first = json.loads((bench / "samples.jsonl").read_text().splitlines()[0])
    assert first["utterance"] == evil, first["utterance"]


# -- manifests and text files -----------------------------------------------------------


def _manifest_field(tmp_path: Path, says: str, **fields) -> None:
    bench = tiny_bench(tmp_path)
    edit_json(bench / "manifest.json", **fields)
    one_line(cli(*run_args(bench, tmp_path / "run")), f"{bench / 'manifest.json'}: {says}")


def manifest_root_a_number(tmp_path: Path) -> None:
    """manifest.json field 'root' is a number: one line naming the field."""
    _manifest_field(tmp_path, "field 'root' must be a string", root=5)


def manifest_root_a_list(tmp_path: Path) -> None:
    """manifest.json field 'root' is a list: one line naming the field."""
    _manifest_field(tmp_path, "field 'root' must be a string", root=["root"])


def manifest_memory_a_list(tmp_path: Path) -> None:
    """manifest.json field 'memory' is a list: one line naming the field (cgb run --memory too)."""
    _manifest_field(tmp_path, "field 'memory' must be an object", memory=[1])
    one_line(cli(*run_args(tmp_path / "bench", tmp_path / "run2", "--memory", "rendered")), "field 'memory'")


def stats_on_truncated_descriptions(tmp_path: Path) -> None:
    """cgb stats on a descriptions.csv cut in the middle of a row: one line naming file and line."""
    bench = built_bench(tmp_path)
    path = bench / "descriptions.csv"
    text = path.read_text(encoding="utf-8")
    path.write_text(text[: text.index("\n", len(text) // 3) + 30], encoding="utf-8")
    one_line(cli("stats", bench, "--no-figure"), str(path), "fields, the header has")


def stats_on_non_utf8_descriptions(tmp_path: Path) -> None:
    """cgb stats on a descriptions.csv with Latin-1 bytes: one line naming file and line."""
    bench = built_bench(tmp_path)
    path = bench / "descriptions.csv"
    path.write_bytes(path.read_bytes().replace(b"table", b"t\xe4ble", 1))
    one_line(cli("stats", bench, "--no-figure"), str(path), "not UTF-8")


# -- the README's Reliability list: scene roots and build folders ------------------------


def _root_copy(tmp_path: Path) -> Path:
    built_bench(tmp_path)
    root = tmp_path / "myroot"
    shutil.copytree((tmp_path / "root").resolve(), root)
    return root


def broken_3rscan_json(tmp_path: Path) -> None:
    """A truncated 3RScan.json: cgb inspect is one line naming the file."""
    root = _root_copy(tmp_path)
    text = (root / "3RScan.json").read_text()
    (root / "3RScan.json").write_text(text[: len(text) // 2])
    one_line(cli("inspect", root), "3RScan.json")


def scan_listed_twice(tmp_path: Path) -> None:
    """3RScan.json lists a rescan twice: one line naming the file and the scan."""
    root = _root_copy(tmp_path)
    index = json.loads((root / "3RScan.json").read_text())
    index[0]["scans"].append(dict(index[0]["scans"][0]))
    (root / "3RScan.json").write_text(json.dumps(index))
    one_line(cli("inspect", root), "3RScan.json", index[0]["scans"][0]["reference"])


def transform_not_rigid(tmp_path: Path) -> None:
    """A rescan transform scaled by 2 (not rigid): one line naming the file and the field."""
    root = _root_copy(tmp_path)
    index = json.loads((root / "3RScan.json").read_text())
    scan = index[0]["scans"][0]
    scan["transform"] = [v * 2 if i % 5 == 0 and i < 15 else v for i, v in enumerate(scan["transform"])]
    (root / "3RScan.json").write_text(json.dumps(index))
    one_line(cli("inspect", root), "3RScan.json", "transform")


def nan_vertex(tmp_path: Path) -> None:
    """A NaN vertex in a scan's OBJ mesh: cgb inspect is one line naming the file."""
    root = _root_copy(tmp_path)
    obj = next(root.rglob("mesh.refined.v2.obj"))
    lines = obj.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("v "))
    lines[k] = "v nan 0 0"
    obj.write_text("\n".join(lines) + "\n")
    one_line(cli("inspect", root), str(obj))


def build_into_a_benchmark_of_other_settings(tmp_path: Path) -> None:
    """cgb build into a benchmark built with --seed 5, with --seed 6: refused naming the difference."""
    bench = built_bench(tmp_path)
    before = (bench / "digests.json").read_bytes()
    one_line(cli("build", tmp_path / "root", "--out", bench, "--samples", 4, "--seed", 6, "--memory-size", "64x48",
                 "-q"), "--seed 5, not 6")
    assert (bench / "digests.json").read_bytes() == before


def build_out_is_a_file(tmp_path: Path) -> None:
    """cgb build --out pointing at a file: one line, exit 2."""
    built_bench(tmp_path)
    (tmp_path / "afile").write_text("x")
    one_line(cli("build", tmp_path / "root", "--out", tmp_path / "afile", "-q"), "afile", "not a folder")


PROBES = [
    index_lists_fewer_frames, index_lists_a_missing_frame, garbled_thumbnail_stack_same_size, garbled_frame_same_size,
    missing_and_extra_memory_files, edited_digests_file, run_on_a_frame_of_another_size,
    run_on_edited_samples_same_size, benchmark_without_digests, rebuild_keeps_identity, empty_samples_file,
    header_only_queries, huge_anchor_ids_literal, nested_anchor_ids_literal, formula_cells_in_samples_csv,
    manifest_root_a_number, manifest_root_a_list, manifest_memory_a_list, stats_on_truncated_descriptions,
    stats_on_non_utf8_descriptions, broken_3rscan_json, scan_listed_twice, transform_not_rigid, nan_vertex,
    build_into_a_benchmark_of_other_settings, build_out_is_a_file,
]
