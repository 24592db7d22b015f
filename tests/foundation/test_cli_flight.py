"""`safenav run`, `sim`, `report`, `eval` refuse bad input with a clear error and exit 2."""

import json
from pathlib import Path

from typer.testing import CliRunner

from agent.cli import app

runner = CliRunner()


def test_run_refuses_an_invalid_config(tmp_path: Path) -> None:
    bad = tmp_path / "agent.yaml"
    bad.write_text("rates:\n  control_hz: 5\n")
    res = runner.invoke(app, ["run", "--config", str(bad)])
    assert res.exit_code == 2
    assert "agent.yaml:2" in res.output and "control_hz" in res.output


def test_run_refuses_a_bad_goal() -> None:
    res = runner.invoke(app, ["run", "--goal", "north"])
    assert res.exit_code == 2 and "NORTH,EAST" in res.output


def test_run_without_a_vehicle_fails_cleanly(tmp_path: Path) -> None:
    cfg = tmp_path / "agent.yaml"
    cfg.write_text(
        f"rules_file: {Path('config/rules.yaml').resolve()}\n"
        "vehicle: {connection_url: 'udpin://127.0.0.1:9', connect_timeout_s: 1}\n"
        "camera: {source: 'http://127.0.0.1:9/none.mjpg'}\n"
    )
    res = runner.invoke(
        app, ["run", "--config", str(cfg), "--goal", "5,0", "--out", str(tmp_path / "rec")]
    )
    assert res.exit_code == 1 and "ConnectTimeout" in res.output
    assert "Traceback" not in res.output


def test_sim_refuses_an_unknown_scenario(tmp_path: Path) -> None:
    res = runner.invoke(app, ["sim", "--scenario", "nowhere", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "nowhere" in res.output


def test_report_refuses_a_folder_that_is_no_record(tmp_path: Path) -> None:
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "not a flight record" in res.output


def test_eval_refuses_bad_seeds(tmp_path: Path) -> None:
    res = runner.invoke(app, ["eval", "--seeds", "9-1", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--seeds" in res.output


def test_sim_and_eval_refuse_an_unknown_vehicle(tmp_path: Path) -> None:
    for cmd in ("sim", "eval"):
        res = runner.invoke(app, [cmd, "--vehicle", "gazebo", "--out", str(tmp_path / cmd)])
        assert res.exit_code == 2 and "'lag' or 'px4_fit'" in res.output, res.output


def test_sim_refuses_a_non_empty_folder_that_is_not_a_record(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["sim", "--scenario", "short", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "not empty" in res.output and "--force" in res.output
    assert (tmp_path / "notes.txt").read_text() == "mine"  # untouched
    assert "Traceback" not in res.output


def test_prepare_record_dir_clears_a_record_and_keeps_other_files(tmp_path: Path) -> None:
    from agent.evaluation.outdir import OutDirError, prepare_record_dir

    rec = tmp_path / "rec"
    (rec / "costmaps").mkdir(parents=True)
    (rec / "costmaps" / "000_end.npz").write_bytes(b"old")
    (rec / "record.json").write_text("{}")
    (rec / "trajectory.png").write_bytes(b"old")
    prepare_record_dir(rec)
    assert list(rec.iterdir()) == []  # an older flight's files cannot mix with the new one
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    (other / "report.md").write_text("old")
    try:
        prepare_record_dir(other)
        raise AssertionError("a foreign folder was accepted")
    except OutDirError as e:
        assert str(other) in str(e)
    prepare_record_dir(other, force=True)
    assert sorted(p.name for p in other.iterdir()) == ["keep.txt"]
    (tmp_path / "file").write_text("x")
    try:
        prepare_record_dir(tmp_path / "file")
        raise AssertionError("a file was accepted as a folder")
    except OutDirError:
        pass


def _events_without_timings(rec: Path) -> list[dict[str, object]]:
    import json

    out = []
    for line in (rec / "events.jsonl").read_text().splitlines():
        e = json.loads(line)
        e.pop("plan_ms", None)  # measured compute time: the one thing that varies
        out.append(e)
    return out


def test_sim_is_reproducible_and_its_seed_is_the_eval_trial(tmp_path: Path) -> None:
    """Issue 17: the same seed gave different numbers (compute time was charged as
    simulated time by default), and `sim --seed 3` was not eval's trial 3."""
    from agent.evaluation.campaign import Trial, run_trial

    runs = []
    for k in (1, 2):
        out = tmp_path / f"sim{k}"
        res = runner.invoke(app, ["sim", "--scenario", "short", "--seed", "3", "--out", str(out)])
        assert res.exit_code == 0, res.output
        runs.append(out)
    a, b = (r / "samples.f64" for r in runs)
    assert a.read_bytes() == b.read_bytes()
    assert _events_without_timings(runs[0]) == _events_without_timings(runs[1])
    trial = Trial("short", "config/agent.yaml", "agent", 3, str(tmp_path / "eval"))
    run_trial(trial)
    assert (trial.dir / "samples.f64").read_bytes() == a.read_bytes()
    assert (runs[0] / "scenario.yaml").is_file()  # the scenario as flown


def test_eval_replay_reruns_one_trial_exactly(tmp_path: Path) -> None:
    camp = tmp_path / "camp"
    res = runner.invoke(app, ["eval", "--scenario", "short", "--seeds", "2", "--out", str(camp)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["eval", "--scenario", "short", "--out", str(camp), "--replay", "2"])
    assert res.exit_code == 0, res.output
    assert "identical to the stored trial" in res.output
    stored = camp / "trials" / "agent" / "seed-2" / "samples.f64"
    stored.write_bytes(stored.read_bytes()[:-8])  # the stored trial is not this flight
    res = runner.invoke(app, ["eval", "--scenario", "short", "--out", str(camp), "--replay", "2"])
    assert res.exit_code == 1 and "DIFFERS" in res.output


def test_sim_and_report_judge_by_the_rules_flown(tmp_path: Path) -> None:
    """`--rules` flies and judges by another rules file (here PX4 SIH's, with `stopped`
    at 1.5 km/h), the stop-sign signals use its `stopped`, and `report` re-judges a record
    by the rules it was flown with unless told otherwise."""
    import numpy as np

    from agent.evaluation import load_record

    px4 = Path("config/rules-px4-sih.yaml").resolve()
    out = tmp_path / "rec"
    res = runner.invoke(app, ["sim", "--rules", str(px4), "--out", str(out)])
    assert res.exit_code == 0, res.output
    summ = json.loads((out / "summary.json").read_text())
    assert summ["judged_by"]["rules_file"] == str(px4)
    assert summ["judged_by"]["definitions"]["stopped"] == "speed_kph < 1.5"
    assert "stopped: `speed_kph < 1.5`" in (out / "report.md").read_text()
    rec = load_record(out)
    assert rec.meta["definitions"]["stopped"] == "speed_kph < 1.5"
    # the vehicle counts as stopped at the sign under 1.5 km/h (not 0.2) in belief and truth
    for flag, speed in (("at_stop", "speed_kph"), ("true_at_stop", "true_speed_kph")):
        k = np.flatnonzero(rec.samples[flag] > 0.5)
        assert len(k), flag
        assert 0.2 < rec.samples[speed][k[0]] < 1.5, (flag, rec.samples[speed][k[0]])
    assert summ["rules"]["R4.2"]["normal"]["triggered"]
    # plans.jsonl says where each route meant to stop and for which mapped sign
    at_sign = [(p, s) for p in rec.plans for s in p["stops"] if s["sign_ne_m"] is not None]
    assert at_sign, "a route stopped at the sign"
    plan, stop = at_sign[0]
    assert stop["sign_ne_m"] in plan["signs_ne_m"]  # planned with the sign not yet served
    assert np.hypot(*np.subtract(stop["at_ne_m"], stop["sign_ne_m"])) <= 0.5 + 0.01
    assert stop["t_s"][1] - stop["t_s"][0] >= 3.0  # rule 4.2's pause
    res = runner.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    again = json.loads((out / "summary.json").read_text())
    assert again["judged_by"]["rules_file"] == str(px4)
    base = Path("config/rules.yaml").resolve()
    res = runner.invoke(app, ["report", str(out), "--rules", str(base)])
    assert json.loads((out / "summary.json").read_text())["judged_by"]["rules_file"] == str(base)


def test_run_and_sim_refuse_a_bad_rules_file(tmp_path: Path) -> None:
    bad = tmp_path / "rules.yaml"
    bad.write_text("version: 1\nextends: missing.yaml\n")
    for cmd in ("run", "sim"):
        res = runner.invoke(app, [cmd, "--rules", str(bad), "--out", str(tmp_path / cmd)])
        assert res.exit_code == 2, (cmd, res.output)
        assert f"{bad}:2: extends:" in res.output and "missing.yaml" in res.output, res.output
