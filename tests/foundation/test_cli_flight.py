"""`safenav run`, `sim`, `report`, `eval` refuse bad input with a clear error and exit 2."""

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
