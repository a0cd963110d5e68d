"""``rvops nightly`` when a worker process dies (killed, out of memory): only its pass fails,
after one retry in a fresh process, and the night's report is still built; output names are
unique per relative path; links out of the incoming folder are refused.

A worker is killed by a ``sitecustomize`` put on the spawned workers' PYTHONPATH: it makes
the analysis of one named pass SIGKILL its own process (a stand-in for the kernel's OOM
killer), every time or only the first time.
"""

from __future__ import annotations

import json
import os
import shutil
import textwrap
from pathlib import Path

import pytest

from tests._support.cli import run_cli

pytestmark = pytest.mark.slow

NIGHT = "2026-12-01"

KILLER = textwrap.dedent(
    """
    import os, signal
    victim, once = os.environ.get("RVOPS_TEST_KILL"), os.environ.get("RVOPS_TEST_KILL_ONCE")
    if victim:
        import rvops.nightly.worker as worker
        analyze_run = worker.analyze_run

        def killing(path, options):
            if os.path.basename(str(path)) == victim:
                if not once or not os.path.exists(once):
                    if once:
                        open(once, "w").close()
                    os.kill(os.getpid(), signal.SIGKILL)
            return analyze_run(path, options)

        worker.analyze_run = killing
    """
)


@pytest.fixture
def killer(tmp_path, monkeypatch):
    """``killer(victim, once=False)``: the workers spawned from now on kill themselves when
    they analyse the pass named ``victim``."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(KILLER)

    def arm(victim: str, once: bool = False) -> None:
        monkeypatch.setenv("PYTHONPATH", str(hook))
        monkeypatch.setenv("RVOPS_TEST_KILL", victim)
        if once:
            monkeypatch.setenv("RVOPS_TEST_KILL_ONCE", str(tmp_path / "killed-once"))

    return arm


def night_report(root: Path) -> dict:
    return json.loads((root / "recordings" / NIGHT / "report.json").read_text())


def test_a_worker_that_dies_fails_only_its_pass_and_the_report_is_built(
    tmp_path, pass_files, make_site, killer
):
    cfg = make_site(tmp_path, pass_files[:3], workers=2, corrupt=False)
    killer("mid.mcap")
    run = run_cli(["nightly", cfg, "--quiet"])
    assert run.code == 1, run.err
    assert "Traceback" not in run.err
    assert "BrokenProcessPool" not in run.err
    failed = [line for line in run.err_lines if line.startswith("rvops: failed: ")]
    assert len(failed) == 1, run.err
    assert "mid.mcap: the worker process analysing it died twice (killed by SIGKILL" in failed[0]
    report = night_report(tmp_path)
    assert sorted(r["name"] for r in report["runs"]) == ["close", "far"]
    assert [f["file"] for f in report["failures"]] == [str(tmp_path / "incoming" / "mid.mcap")]


def test_a_worker_killed_once_is_retried_and_every_pass_analysed(
    tmp_path, pass_files, make_site, killer
):
    cfg = make_site(tmp_path, pass_files[:3], workers=2, corrupt=False)
    killer("close.mcap", once=True)
    run = run_cli(["nightly", cfg, "--quiet"])
    assert run.code == 0, run.err
    assert (tmp_path / "killed-once").exists(), "the kill did not happen"
    report = night_report(tmp_path)
    assert sorted(r["name"] for r in report["runs"]) == ["close", "far", "mid"]
    assert report["failures"] == []


def test_inputs_in_sub_folders_get_unique_output_names(tmp_path, pass_files, make_site):
    cfg = make_site(tmp_path, [], workers=1, corrupt=False)
    text = cfg.read_text().replace(
        'incoming = "incoming"', 'incoming = "incoming"\nglob = "**/*.mcap"'
    )
    cfg.write_text(text)
    incoming = tmp_path / "incoming"
    (incoming / "a").mkdir()
    shutil.copy(pass_files[0], incoming / "a" / "b.mcap")
    shutil.copy(pass_files[1], incoming / "a__b.mcap")
    run = run_cli(["nightly", cfg, "--quiet"])
    assert run.code == 0, run.err
    night = tmp_path / "recordings" / NIGHT
    assert (night / "a" / "b.summary.json").is_file()
    assert (night / "a__b.summary.json").is_file()
    inputs = {json.loads(p.read_text())["input"] for p in night.rglob("*.nightly.json")}
    assert inputs == {str(incoming / "a" / "b.mcap"), str(incoming / "a__b.mcap")}
    assert sorted(r["name"] for r in night_report(tmp_path)["runs"]) == ["a/b", "a__b"]


def test_a_link_out_of_the_incoming_folder_is_refused(tmp_path, pass_files, make_site):
    cfg = make_site(tmp_path, pass_files[:1], workers=1, corrupt=False)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    shutil.copy(pass_files[1], outside / "secret.mcap")
    link = tmp_path / "incoming" / "linked.mcap"
    link.symlink_to(outside / "secret.mcap")
    run = run_cli(["nightly", cfg, "--quiet"])
    assert run.code == 1, run.err
    failed = [line for line in run.err_lines if line.startswith("rvops: failed: ")]
    assert failed == [
        f"rvops: failed: {link}: a link that leads outside the incoming folder "
        f"{tmp_path / 'incoming'} (to {outside / 'secret.mcap'}); refused"
    ]
    night = tmp_path / "recordings" / NIGHT
    assert not list(night.glob("linked.*"))
    assert [r["name"] for r in night_report(tmp_path)["runs"]] == [pass_files[0].stem]


def test_a_name_that_is_not_utf8_and_a_link_to_nothing_are_refused_and_the_report_built(
    tmp_path, pass_files, make_site
):
    cfg = make_site(tmp_path, pass_files[:1], workers=1, corrupt=False)
    incoming = tmp_path / "incoming"
    odd = Path(os.fsdecode(bytes(incoming) + b"/na\xffme.mcap"))
    shutil.copy(pass_files[1], odd)
    dangling = incoming / "gone.mcap"
    dangling.symlink_to(tmp_path / "nowhere.mcap")
    run = run_cli(["nightly", cfg, "--quiet"])
    assert run.code == 1, run.err
    assert "Traceback" not in run.err, run.err
    failed = sorted(line for line in run.err_lines if line.startswith("rvops: failed: "))
    assert failed == [
        f"rvops: failed: {dangling}: a link to nothing ({tmp_path / 'nowhere.mcap'})",
        f"rvops: failed: {incoming}/na\\xffme.mcap: the path is not valid UTF-8 (\\x.. marks "
        "the bytes that are not); rvops writes names into its outputs, which hold text: "
        "rename it",
    ]
    assert [r["name"] for r in night_report(tmp_path)["runs"]] == [pass_files[0].stem]
    failures = json.loads((tmp_path / "recordings" / NIGHT / "failures.json").read_text())
    assert sorted(f["file"] for f in failures["failures"]) == sorted(
        [str(dangling), f"{incoming}/na\\xffme.mcap"]
    )
