"""Outputs that cannot be written, through ``rvops analyze``: one line, exit 2, nothing left
behind (no temporary, no partial set) — and the output set as a unit: the summary's
manifest, kill leftovers removed by the next run, mixed sets refused by ``rvops report``.

A full disk needs a small filesystem: as root the test mounts a tmpfs in a private mount
namespace of its own subprocess (``unshare --mount``), which disappears with it; a read-only
folder is a read-only tmpfs there (root ignores permission bits), else ``chmod``. Without
either the test skips, saying why. A file-size limit is ``RLIMIT_FSIZE`` in a subprocess.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rvops.atomic import TMP_MARK
from tests._support import passes
from tests._support.cli import assert_one_line_error, files_in, run_cli

OUTPUTS = ["out.epochs.parquet", "out.rrd", "out.summary.json"]
CLI_TIMEOUT_S = 300
ENV = os.environ | {"RERUN_ANALYTICS": "off", "MPLBACKEND": "Agg"}
OUTPUT_SIZE_SPREAD_B = 512  # an output's size from run to run, at most (well within a page)


@pytest.fixture(scope="module")
def pass_and_cfg(tmp_path_factory):
    folder = tmp_path_factory.mktemp("in")
    return passes.write_pass(folder / "pass.mcap", n=40), passes.fast_config(folder)


@pytest.fixture(scope="module")
def output_sizes(tmp_path_factory, pass_and_cfg):
    """Bytes of each output of the pass (to size a filesystem that fills up at one of them)."""
    mcap, cfg = pass_and_cfg
    out = tmp_path_factory.mktemp("sizes")
    assert run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", out / "out.rrd"]).code == 0
    return {p.name: p.stat().st_size for p in out.iterdir()}


def rvops_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "rvops.cli", *map(str, args)]


def private_mount_available() -> str | None:
    """None if this process can mount a tmpfs in a private namespace, else why not."""
    if os.geteuid() != 0:
        return "needs root (a private mount namespace with a tmpfs)"
    if shutil.which("unshare") is None:
        return "needs unshare (util-linux)"
    probe = subprocess.run(
        ["unshare", "--mount", "--propagation", "private", "sh", "-c",
         "mount -t tmpfs -o size=4k tmpfs /mnt"],
        capture_output=True,
    )  # fmt: skip
    return None if probe.returncode == 0 else f"cannot mount a tmpfs: {probe.stderr!r}"


def on_tmpfs(mount: Path, options: str, args: list) -> tuple[int, str, list[str]]:
    """Run ``rvops ARGS`` with a tmpfs (mount options) at ``mount`` in a private namespace:
    (exit code, stderr, what the tmpfs holds afterwards, hidden files included)."""
    mount.mkdir()
    script = (
        f'mount -t tmpfs -o {options} tmpfs "{mount}" || exit 99; "$@"; echo "rc=$?"; '
        f'ls -A "{mount}"'
    )
    r = subprocess.run(
        ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh",
         *rvops_cmd(*args)],
        capture_output=True, text=True, env=ENV, timeout=CLI_TIMEOUT_S,
    )  # fmt: skip
    assert r.returncode != 99, r.stderr
    lines = r.stdout.splitlines()
    rc_line = next(i for i, line in enumerate(lines) if line.startswith("rc="))
    return int(lines[rc_line][3:]), r.stderr, lines[rc_line + 1 :]


def assert_one_error_line(stderr: str, words: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("rvops: error: "), stderr
    assert words in lines[0], lines[0]
    return lines[0]


def pages_kib(n_bytes: int) -> int:
    return 4 * math.ceil(n_bytes / 4096)


@pytest.mark.slow
@pytest.mark.parametrize("fills_at", ["out.rrd", "out.epochs.parquet", "out.summary.json"])
def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, pass_and_cfg, output_sizes, fills_at):
    why = private_mount_available()
    if why:
        pytest.skip(f"full-disk test {why}")
    mcap, cfg = pass_and_cfg
    before = {"out.rrd": [], "out.epochs.parquet": ["out.rrd"]}.get(
        fills_at, ["out.rrd", "out.epochs.parquet"]
    )
    # the outputs before it counted at their smallest (the .rrd's size varies between runs: 183
    # bytes over 8 runs, its wall-clock log times compress differently), plus one page: they
    # fit at their largest, and the output to fill, more than a page, does not
    assert output_sizes[fills_at] > 4096
    size_kib = 4 + sum(pages_kib(output_sizes[name] - OUTPUT_SIZE_SPREAD_B) for name in before)
    mount = tmp_path / "small"
    code, err, left = on_tmpfs(
        mount,
        f"size={size_kib}k",
        ["analyze", mcap, "-q", "--config", cfg, "-o", mount / "out.rrd"],
    )
    assert code == 2, err
    line = assert_one_error_line(err, "cannot write (No space left on device); nothing was written")
    assert f"{mount / fills_at}:" in line
    assert left == [], f"left on the full disk: {left}"


def test_a_read_only_folder_is_refused_before_the_analysis(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    folder = tmp_path / "ro"
    args = ["analyze", mcap, "-q", "--config", cfg, "-o", folder / "out.rrd"]
    if os.geteuid() != 0:
        folder.mkdir()
        folder.chmod(0o555)
        try:
            run = run_cli(args)
        finally:
            folder.chmod(0o755)
        assert_one_line_error(run, f"the folder {folder} is read-only", exit_code=2)
        assert files_in(folder) == []
        return
    why = private_mount_available()
    if why:
        pytest.skip(f"read-only folder as root {why}")
    code, err, left = on_tmpfs(folder, "ro", args)
    assert code == 2, err
    assert_one_error_line(err, f"the folder {folder} is read-only")
    assert left == []


def test_a_file_size_limit_is_one_line_and_leaves_nothing(tmp_path, pass_and_cfg, output_sizes):
    mcap, cfg = pass_and_cfg
    limit = output_sizes["out.rrd"] // 2

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    out = tmp_path / "out"
    out.mkdir()
    r = subprocess.run(
        rvops_cmd("analyze", mcap, "-q", "--config", cfg, "-o", out / "out.rrd"),
        capture_output=True, text=True, env=ENV, timeout=CLI_TIMEOUT_S,
        preexec_fn=limit_file_size,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert_one_error_line(r.stderr, f"{out / 'out.rrd'}: cannot write (File too large)")
    assert files_in(out) == []


def test_output_naming_an_existing_folder(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    (tmp_path / "out.rrd").mkdir()
    run = run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd"])
    assert_one_line_error(run, f"{tmp_path / 'out.rrd'}: is a folder", exit_code=2)
    assert files_in(tmp_path) == ["out.rrd"], "temporaries left beside the folder"


def test_output_under_a_regular_file(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    (tmp_path / "notes.txt").write_text("a file, not a folder\n")
    run = run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "notes.txt/x/out.rrd"])
    assert_one_line_error(run, f"{tmp_path / 'notes.txt'} is a file, not a folder", exit_code=2)
    assert files_in(tmp_path) == ["notes.txt"]


# ---------------------------------------------------------------- the output set as a unit


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_summary_carries_the_size_and_hash_of_the_other_two(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    assert run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd"]).code == 0
    outputs = json.loads((tmp_path / "out.summary.json").read_text())["outputs"]
    for role, name in (("recording", "out.rrd"), ("epoch_table", "out.epochs.parquet")):
        path = tmp_path / name
        assert outputs[role] == {"file": name, "bytes": path.stat().st_size, "sha256": sha256(path)}


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_next_run_removes_temporaries_of_dead_processes_only(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    dead, alive = dead_pid(), os.getppid()
    stale = [
        tmp_path / f".out{TMP_MARK}-{dead}.rrd",
        tmp_path / f".out.epochs{TMP_MARK}-{dead}.parquet",
    ]
    running = tmp_path / f".other{TMP_MARK}-{alive}.rrd"  # another rvops, still writing
    for p in [*stale, running]:
        p.write_bytes(b"half")
    assert run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd"]).code == 0
    assert files_in(tmp_path) == sorted([running.name, *OUTPUTS])


@pytest.mark.slow
def test_sigkill_while_writing_then_the_next_run_leaves_one_complete_set(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    args = rvops_cmd("analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd")
    for _ in range(5):  # the write lasts a few tens of ms: poll for its temporaries
        proc = subprocess.Popen(args, env=ENV, stderr=subprocess.DEVNULL)
        while proc.poll() is None and not any(TMP_MARK in n for n in os.listdir(tmp_path)):
            time.sleep(0.0005)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if any(TMP_MARK in n for n in os.listdir(tmp_path)):
            break
        for p in tmp_path.iterdir():
            p.unlink()
    else:
        pytest.fail("the kill never landed during the write")
    assert not (tmp_path / "out.summary.json").exists()  # no commit record: not a run
    assert run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd"]).code == 0
    assert files_in(tmp_path) == OUTPUTS


def test_report_refuses_a_mixed_output_set(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    runs = tmp_path / "runs"
    other = tmp_path / "other"
    for folder, extra in ((runs, []), (other, ["--model", "hifi"])):
        assert (
            run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", folder / "a.rrd", *extra]).code
            == 0
        )
    shutil.copy(runs / "a.summary.json", runs / "b.summary.json")
    shutil.copy(runs / "a.epochs.parquet", runs / "b.epochs.parquet")
    # the state a kill between the renames of two analyses of b would leave, or a partial copy
    shutil.copy(other / "a.rrd", runs / "b.rrd")
    summary = json.loads((runs / "b.summary.json").read_text())
    for entry in summary["outputs"].values():
        entry["file"] = entry["file"].replace("a.", "b.", 1)
    (runs / "b.summary.json").write_text(json.dumps(summary))
    refused = _the_refused_run(runs, tmp_path / "report.html")
    assert refused["file"] == str(runs / "b.summary.json")
    assert "its recording b.rrd is not the file it was written with" in refused["error"]


def _the_refused_run(runs, html) -> dict:
    """The one failure of the report over ``runs``, whose only accepted run is ``a``."""
    run = run_cli(["report", runs, "-o", html])
    assert run.code == 0, run.err
    report = json.loads(html.with_suffix(".json").read_text())
    assert [r["name"] for r in report["runs"]] == ["a"]
    [refused] = report["failures"]
    return refused


@pytest.mark.parametrize(
    "edit, problem",
    [
        (lambda s: s["total_collision_probability_formulas"].update(goggin_eq12={}), "not of type"),
        (lambda s: s.update(schema_version=float("nan")), "schema_version"),
        (lambda s: s.update(peak_pc="high"), "peak_pc: 'high' is not of type"),
    ],
)
def test_report_refuses_a_summary_edited_out_of_its_schema(tmp_path, pass_and_cfg, edit, problem):
    """The sha256 manifest covers the recording and the table, not the summary itself: an
    edited summary is caught by its schema (a dict for a Pc was a TypeError traceback)."""
    mcap, cfg = pass_and_cfg
    runs = tmp_path / "runs"
    for name in ("a", "b"):
        out = runs / f"{name}.rrd"
        assert run_cli(["analyze", mcap, "-q", "--config", cfg, "-o", out]).code == 0
    summary = json.loads((runs / "b.summary.json").read_text())
    edit(summary)
    (runs / "b.summary.json").write_text(json.dumps(summary))
    refused = _the_refused_run(runs, tmp_path / "report.html")
    assert "does not match the summary schema" in refused["error"]
    assert problem in refused["error"]


@pytest.mark.slow
def test_sigterm_while_writing_exits_143_in_one_line_and_leaves_nothing(tmp_path, pass_and_cfg):
    mcap, cfg = pass_and_cfg
    args = rvops_cmd("analyze", mcap, "-q", "--config", cfg, "-o", tmp_path / "out.rrd")
    for _ in range(5):  # the write lasts a few tens of ms: poll for its temporaries
        proc = subprocess.Popen(args, env=ENV, stderr=subprocess.PIPE, text=True)
        while proc.poll() is None and not any(TMP_MARK in n for n in os.listdir(tmp_path)):
            time.sleep(0.0005)
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate()[1]
        if proc.returncode == 128 + signal.SIGTERM:
            break
        for p in tmp_path.iterdir():
            p.unlink()
    else:
        pytest.fail("the SIGTERM never landed during the write")
    assert err.splitlines() == ["rvops: terminated (SIGTERM); nothing half-written is left"]
    assert files_in(tmp_path) == []  # the temporaries removed by the process itself
