"""The console script: every registered subcommand loads and documents itself; bad input is a message."""
import subprocess
import sys

from click.testing import CliRunner

from hybrid_tio.app.cli import COMMANDS, LazyGroup, cli


def test_every_registered_command_has_help():
    runner = CliRunner()
    names = LazyGroup().list_commands(None)
    assert "run" in names
    for name in names:
        res = runner.invoke(cli, [name, "--help"])
        assert res.exit_code == 0, (name, res.output)
        assert "Usage:" in res.output


def test_registry_names_existing_modules_only_or_absent():
    # A command listed in COMMANDS either loads or is not built yet; it never half-loads.
    for name in COMMANDS:
        LazyGroup._load(name)


def test_data_error_becomes_message_not_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hybrid_tio.app.cli", "run", "--mode", "imu", "--sequence", str(tmp_path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "sequence.yaml not found" in proc.stderr
    assert "Traceback" not in proc.stderr
