"""The console script: every registered subcommand loads and documents itself; the error contract holds
end to end (the project's errors are one line and exit code 2, a failed run exits 1, never a traceback)."""
import json
import subprocess
import sys

import pytest
import yaml
from click.testing import CliRunner

from hybrid_tio.app import cli as cli_module
from hybrid_tio.app.cli import COMMANDS, CommandLoadError, LazyGroup, cli
from hybrid_tio.core.config_tree import to_dict
from hybrid_tio.core.relpose import write_measurements
from hybrid_tio.factors.graph_config import GraphConfig
from tests.support.cli import run_cli
from tests.support.sequences import write_tiny_sequence

REGISTERED = {"simulate", "validate", "import", "eval", "run", "train", "model-info", "export", "bench", "study",
              "report", "demo", "calibrate"}


def test_every_registered_command_loads_and_has_help():
    assert set(COMMANDS) == REGISTERED  # a command that disappears from the registry is noticed here
    runner = CliRunner()
    assert LazyGroup().list_commands(None) == sorted(REGISTERED)
    for name in sorted(REGISTERED):
        res = runner.invoke(cli, [name, "--help"])
        assert res.exit_code == 0, (name, res.output)
        assert "Usage:" in res.output


def test_a_command_whose_module_is_gone_is_an_error_not_silently_missing(monkeypatch, capsys):
    monkeypatch.setitem(COMMANDS, "ghost", "hybrid_tio.app.commands.ghost:ghost")
    with pytest.raises(CommandLoadError, match=r"'ghost' cannot be loaded.*ModuleNotFoundError"):
        LazyGroup._load("ghost")
    code, _, err = run_cli(["--help"], capsys)
    assert code == 1 and "command 'ghost' cannot be loaded" in err
    monkeypatch.setitem(COMMANDS, "ghost", "hybrid_tio.app.commands.run:no_such_object")
    with pytest.raises(CommandLoadError, match="AttributeError"):
        LazyGroup._load("ghost")


def test_data_error_becomes_message_not_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hybrid_tio.app.cli", "run", "--mode", "imu", "--sequence",
                           str(tmp_path),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "sequence.yaml not found" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.fixture
def short_imu_sequence(tmp_path):
    """A tiny sequence whose IMU stream spans 30 ms (4 samples at 100 Hz): too short for one keyframe interval."""
    root = write_tiny_sequence(tmp_path / "seq")
    csv = root / "imu" / "data.csv"
    lines = csv.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if not ln.startswith("#")]
    csv.write_text("\n".join(header + rows[10:14]) + "\n")
    return root


def test_graph_on_a_30ms_imu_stream_is_a_one_line_error(short_imu_sequence, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(["run", "--mode", "graph", "--oracle", "0.002,0.005", "--sequence", str(short_imu_sequence),
                            "--out", str(out)], capsys)
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "the IMU spans 0.030 s" in err
    assert json.loads((out / "run.json").read_text())["status"] == "failed"


def test_graph_that_fuses_no_measurement_is_failed_and_exits_1(tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    empty = tmp_path / "measurements.csv"
    write_measurements(empty, [])
    code, out_text, _ = run_cli(["run", "--mode", "graph", "--measurements", str(empty), "--sequence", str(seq),
                                 "--out", str(tmp_path / "out")], capsys)
    assert code == 1 and "status failed" in out_text
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["status"] == "failed" and rec["measurements_used"] == 0 and rec["keyframes"] >= 2
    assert any(e["type"] == "warning" and "not one relative pose was fused" in e["message"] for e in rec["events"])


@pytest.mark.parametrize("override, field",
                         [("smoother.lag_s=-1", "smoother.lag_s"), ("relpose.robust_k=0", "relpose.robust_k"),
                                             ("relpose.chi2_gate=-3", "relpose.chi2_gate")])
def test_out_of_range_override_is_a_config_error_naming_the_field(override, field, tmp_path, capsys):
    seq = write_tiny_sequence(tmp_path / "seq")
    code, _, err = run_cli(["run", "--mode", "graph", "--oracle", "0.002,0.005", "--sequence", str(seq),
                            "--out", str(tmp_path / "out"), "--set", override], capsys)
    assert code == 2 and err.startswith(f"error: graph params.{field} = ") and "must be > 0" in err


def test_show_config_prints_the_resolved_tree_with_its_docs(capsys):
    code, out, _ = run_cli(["run", "--show-config", "graph", "--set", "smoother.lag_s=3"], capsys)
    assert code == 0
    assert "  lag_s: 3.0  # Fixed lag of the IncrementalFixedLagSmoother, s." in out.splitlines()
    expected = to_dict(GraphConfig())
    expected["smoother"]["lag_s"] = 3.0
    assert yaml.safe_load(out) == expected  # the docs are comments: the text is the tree itself


def test_every_mode_has_a_config_tree_to_show():
    from hybrid_tio.app.commands.run import CONFIG_TREES
    from hybrid_tio.app.runner import MODES

    assert set(CONFIG_TREES) == set(MODES)  # the learned modes' is learned/inference_config.py


@pytest.mark.parametrize("mode, override", [("graph", "smoother.lag_s=3"), ("imu", "output_rate_hz=20")])
def test_show_config_is_what_the_run_records(mode, override, tmp_path, capsys):
    """The tree --show-config prints is the one the estimator ran with (config.yaml and run.json's config)."""
    seq = write_tiny_sequence(tmp_path / "seq")
    code, shown, _ = run_cli(["run", "--show-config", mode, "--set", override], capsys)
    assert code == 0
    code, _, _ = run_cli(["run", "--mode", mode, "--oracle", "0.002,0.005", "--sequence", str(seq),
                          "--out", str(tmp_path / "out"), "--set", override], capsys)
    assert code == 0
    recorded = yaml.safe_load((tmp_path / "out" / "config.yaml").read_text())
    assert recorded == yaml.safe_load(shown) == json.loads((tmp_path / "out" / "run.json").read_text())["config"]


def test_project_errors_and_os_errors_exit_2_other_exceptions_keep_their_traceback(monkeypatch, capsys):
    from hybrid_tio.core.errors import EstimationError

    def fail_with(exc):
        def boom(*args, **kwargs):
            raise exc
        monkeypatch.setattr(cli_module.cli, "main", boom)

    fail_with(EstimationError("smoother said:\n  indeterminate system"))
    code, _, err = run_cli(["run"], capsys)
    assert (code, err) == (2, "error: smoother said: indeterminate system\n")
    fail_with(PermissionError(13, "Permission denied", "/out"))
    code, _, err = run_cli(["run"], capsys)
    assert code == 2 and "Permission denied" in err
    fail_with(KeyError("a bug"))
    with pytest.raises(KeyError):
        cli_module.main()
