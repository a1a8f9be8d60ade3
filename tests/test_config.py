"""Parameter file validation and the CLI's one-line errors (exit 2, no traceback)."""
import subprocess
import sys

import pytest
from ddtrack.codegen import config
from ddtrack.codegen.errors import ParamError
from ddtrack.hil.cli.main import main


def _write(tmp_path, text):
    p = tmp_path / "p.toml"
    p.write_text(text)
    return str(p)


def _defaults_with(old, new):
    text = config.defaults_text()
    assert old in text
    return text.replace(old, new, 1)


BAD = [
    ("J = 0.015", "J = -0.015", "robot.J = -0.015: must be > 0"),
    ("Ts = 0.01", "Ts = 0.0", "control.Ts = 0.0: must be > 0"),
    ("Ts = 0.01", "Ts = -0.01", "control.Ts = -0.01: must be > 0"),
    ("kp = 0.07425", "kp = nan", "pid.kp = nan: must be finite"),
    ("La = 0.036", "La = \"big\"", "robot.La = 'big': must be a number"),
    ("km = 0.075              # [0.0001, 10] N m/A, torque constant\n", "", "robot.km = None: field is missing"),
    ("mode = \"incremental\"", "mode = \"sideways\"", "flc.mode = 'sideways'"),
    ("resolution = 100", "resolution = 1", "flc.resolution = 1: must be >= 2"),
    ("[pid]", "[pid]\nki2 = 1.0", "pid.ki2 = 1.0: unknown field"),
    ("start = \"path\"", "start = \"moon\"", "scenario.start = 'moon'"),
    ("R = [[1.0, 0.0], [0.0, 1.0]]", "R = [[1.0, 0.0]]", "lqr.R"),
]


@pytest.mark.parametrize("old, new, msg", BAD)
def test_invalid_values_name_the_field(tmp_path, old, new, msg):
    with pytest.raises(ParamError) as exc:
        config.load(_write(tmp_path, _defaults_with(old, new)))
    assert msg in str(exc.value)


def test_defaults_load_and_every_field_is_required():
    cfg = config.load()
    assert cfg.robot.La == 0.036 and cfg.robot_set("calibrated").robot.La == 0.0036
    assert cfg.robot_set("calibrated").robot.J == cfg.robot.J


def test_broken_toml_and_missing_file(tmp_path):
    with pytest.raises(ParamError, match="not valid TOML"):
        config.load(_write(tmp_path, "[robot\nJ = "))
    with pytest.raises(ParamError, match="cannot be read"):
        config.load(tmp_path / "nope.toml")


@pytest.mark.parametrize("argv, msg", [
    (["simulate", "--controller", "mpc", "--trajectory", "circle", "--test", "1"], "--controller = 'mpc'"),
    (["simulate", "--controller", "lqr", "--trajectory", "square", "--test", "1"], "--trajectory = 'square'"),
    (["simulate", "--controller", "lqr", "--trajectory", "s", "--test", "3"], "--test = '3'"),
    (["simulate", "--controller", "lqr", "--trajectory", "s", "--test", "1", "--start", "1,2"], "--start = '1,2'"),
])
def test_cli_bad_choices_exit_2(capsys, argv, msg):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err


def test_cli_bad_params_file_exit_2_no_traceback(tmp_path):
    path = _write(tmp_path, _defaults_with("J = 0.015", "J = -1"))
    proc = subprocess.run([sys.executable, "-m", "ddtrack.hil.cli", "reproduce", "--params", path, "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "ddtrack: error: robot.J = -1: must be > 0"
    assert proc.stdout == ""


def test_cli_non_pd_q_exit_2(tmp_path, capsys):
    path = _write(tmp_path, _defaults_with("[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]",
                                           "[0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"))
    assert main(["simulate", "--params", path, "--controller", "lqr", "--trajectory", "s", "--test", "1"]) == 2
    assert "lqr.Q is not positive semidefinite" in capsys.readouterr().err


def test_params_command_prints_the_defaults(capsys):
    assert main(["params"]) == 0
    assert capsys.readouterr().out == config.defaults_text()
