"""The document is the contract: a file written with PLAIN mcap library calls, following only
docs/mcap-schema.md (no rvops code on the writing side), reads correctly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from rvops.telemetry import schema as sch
from rvops.telemetry.mcap_io import open_run
from tests._support.cli import run_cli
from tests._support.passes import fast_config

SCHEMAS = Path(__file__).resolve().parents[2] / "rvops" / "telemetry" / "schemas"
EPOCH_NS = 1893456000 * 10**9  # 2030-01-01T00:00:00Z (doc §5)


def write_per_document(path: Path) -> None:
    """Doc §5 example, extended to every topic and an extra foreign topic."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="my-gnc-export")
        w.add_metadata(
            "rvops.run",
            {
                "schema_version": "1.0",
                "scenario": "demo",
                "seed": "",
                "central_body": "mars",
                "epoch_utc": "2030-01-01T00:00:00Z",
                "chief_orbit": json.dumps(
                    {
                        "a_m": 3875190.0,
                        "e": 0.0,
                        "i_rad": 0.0,
                        "raan_rad": 0.0,
                        "argp_rad": 0.0,
                        "nu0_rad": 0.0,
                    }
                ),
                "hardbody_radius_m": "1.5",
                "target_box_half_extents_m": "[2.0, 2.0, 2.0]",
                "p_fault_per_observation": "1e-4",
                "p_fault_per_maneuver": "1e-3",
            },
        )
        ch = {}
        for stem, topic, name in [
            ("relative_position", "/rvops/relative_position", "rvops.RelativePosition"),
            ("maneuver", "/rvops/maneuver", "rvops.Maneuver"),
            ("truth", "/rvops/truth", "rvops.Truth"),
            ("onboard_estimate", "/rvops/onboard_estimate", "rvops.OnboardEstimate"),
            ("event", "/rvops/event", "rvops.Event"),
        ]:
            sid = w.register_schema(
                name=name, encoding="jsonschema", data=(SCHEMAS / f"{stem}.json").read_bytes()
            )
            ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        other = w.register_channel(topic="/camera/image", message_encoding="json", schema_id=0)

        def put(topic, t_ns, body, seq=0):
            msg = {"schema_version": "1.0", "t_s": t_ns / 1e9, **body}
            w.add_message(
                channel_id=ch.get(topic, other),
                log_time=EPOCH_NS + t_ns,
                publish_time=EPOCH_NS + t_ns,
                sequence=seq,
                data=json.dumps(msg).encode(),
            )

        put("/rvops/event", 0, {"kind": "phase", "text": "hold"})
        for i, t_ns in enumerate(range(0, 100 * 10**9, 10**9)):
            put(
                "/rvops/relative_position",
                t_ns,
                {
                    "position_m": [0.0, 50.0 - i * 0.1, 0.0],
                    "sigma_m": [0.1, 0.2, 0.3],
                    "frame": "RIC",
                    "sensor_id": "lidar",
                },
                i,
            )
            put(
                "/rvops/truth",
                t_ns,
                {"state": [0.0, 50.0 - i * 0.1, 0.0, 0.0, -0.1, 0.0], "frame": "RIC"},
                i,
            )
            put("/camera/image", t_ns, {"pixels": []})
        put(
            "/rvops/maneuver",
            50 * 10**9,
            {
                "dv_mps": [0.01, 0.0, 0.0],
                "frame": "RIC",
                "magnitude_sigma_frac": 0.015,
                "pointing_sigma_rad": 0.015,
                "kind": "radial_impulse",
                "executed": True,
            },
        )
        put(
            "/rvops/onboard_estimate",
            10 * 10**9,
            {
                "x": [0, 49, 0, 0, -0.1, 0],
                "P": np.diag([1.0, 1, 1, 1e-4, 1e-4, 1e-4]).ravel().tolist(),
                "frame": "LVLH",
            },
        )
        w.finish()


def test_plain_mcap_file_reads_correctly(tmp_path):
    path = tmp_path / "plain.mcap"
    write_per_document(path)
    with open_run(path) as run:
        recs = list(run.iter_records())
        assert run.metadata.central_body == "mars"
        assert run.metadata.chief_orbit().a_m == 3875190.0
        assert run.metadata.target_box_half_extents_m == (2.0, 2.0, 2.0)
        assert run.metadata.seed is None
        assert run.summary.message_counts["/rvops/relative_position"] == 100
        assert run.summary.unknown_topics == {"/camera/image": 100}
        assert run.skipped_topics == {"/camera/image": 100}
        assert (run.summary.start_time_s, run.summary.end_time_s) == (0.0, 99.0)
    meas = [r for r in recs if type(r).__name__ == "MeasurementRecord"]
    assert [m.t_s for m in meas] == [float(i) for i in range(100)]
    np.testing.assert_array_equal(meas[3].position_m, [0.0, 50.0 - 0.3, 0.0])
    np.testing.assert_array_equal(meas[3].covariance_m2, np.diag(np.array([0.1, 0.2, 0.3]) ** 2))
    assert meas[3].record == f"{path} /rvops/relative_position #3"
    times = [r.t_s for r in recs]
    assert times == sorted(times)  # log-time order although written out of order
    assert run.reordered == 2  # maneuver at 50 s and estimate at 10 s were written last
    kinds = {type(r).__name__ for r in recs}
    assert kinds == {
        "MeasurementRecord",
        "TruthRecord",
        "ManeuverRecord",
        "OnboardEstimateRecord",
        "EventRecord",
    }


DOC = Path(__file__).resolve().parents[2] / "docs" / "mcap-schema.md"


def quoted_schemas() -> dict[str, dict]:
    """topic -> the JSON Schema docs/mcap-schema.md §3.1 quotes for it."""
    section = DOC.read_text().split("### 3.1 ")[1].split("\n## 4.")[0]
    out = {}
    for part in section.split("\n`/rvops/")[1:]:
        topic = "/rvops/" + part.split("`", 1)[0]
        out[topic] = json.loads(part.split("```json\n")[1].split("```")[0])
    return out


def test_the_document_quotes_every_schema_exactly():
    assert quoted_schemas() == {topic: sch.schema_dict(topic) for topic in sch.TOPICS}


def test_the_documented_example_runs_and_reads(tmp_path, monkeypatch):
    """Execute the §5 code block of docs/mcap-schema.md verbatim, with the schema it reads
    saved from §3.1 of the same page (not from the rvops source tree), then read its output."""
    section = DOC.read_text().split("## 5.")[1].split("## 6.")[0]
    code = section.split("```python\n")[1].split("```")[0]
    schema = quoted_schemas()["/rvops/relative_position"]
    (tmp_path / "relative_position.json").write_text(json.dumps(schema, indent=2))
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/mcap-schema.md §5", "exec"), {})
    with open_run(tmp_path / "run.mcap") as run:
        recs = list(run.iter_records())
        assert run.metadata.scenario == "demo"
    assert [r.t_s for r in recs] == [float(i) for i in range(100)]
    np.testing.assert_array_equal(recs[-1].position_m, [0.0, 50.0, 0.0])
    np.testing.assert_array_equal(recs[-1].covariance_m2, np.diag(np.array([0.1, 0.1, 0.1]) ** 2))
    run = run_cli(["analyze", tmp_path / "run.mcap", "-q", "--config", fast_config(tmp_path)])
    assert run.code == 0, run.err
    # a clean 100-s hold, shorter than the arming time: the one line says it has no verdict
    assert len(run.err_lines) == 1, run.err
    assert "the pass ended before the monitor armed" in run.err_lines[0]
    summary = json.loads((tmp_path / "run.summary.json").read_text())
    assert summary["navigation"]["ever_healthy"] is True
    assert summary["input_warnings"] == {}  # nothing odd
    assert summary["lost_messages"] == 0  # nothing lost
    assert summary["recovered"] is None
