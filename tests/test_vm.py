"""Tests of ddtrack.hil.can.vm.

Everything except the ``vmboot`` test runs on the host without booting a VM.
The ``vmboot`` test boots the real VM (~15-25 s per boot, TCG) and only runs
with ``DDTRACK_VM_TESTS=1`` (never inside the VM itself).
"""

from __future__ import annotations

import json
import os
import shlex
import stat
import subprocess
import sys
import textwrap

import pytest
from ddtrack.hil.can import vm

TRICKY = ["python3", "-c", "print('a b')", "two words", 'dq"uote', "sq'uote",
          "$HOME", "`id`", "a;b&&c|d", "", "back\\slash", "new\nline", "*"]


# ------------------------------------------------------------ CLI parsing
def test_parse_full_command_line():
    args = vm.build_parser().parse_args(
        ["--timeout", "30", "--rwdir", "/a", "--rwdir", "/b", "--memory", "2G",
         "--", "python3", "-m", "pytest", "-q", "--timeout", "5"])
    assert args.timeout == 30
    assert args.rwdir == ["/a", "/b"]
    assert args.memory == "2G" and args.cpus == 2
    assert not args.setup_only
    # options after `--` belong to the command, not to us
    assert vm._strip_dashdash(args.cmd) == ["python3", "-m", "pytest", "-q", "--timeout", "5"]


def test_parse_without_dashdash_and_setup_only():
    args = vm.build_parser().parse_args(["echo", "hi", "--x"])
    assert vm._strip_dashdash(args.cmd) == ["echo", "hi", "--x"]
    args = vm.build_parser().parse_args(["--setup-only"])
    assert args.setup_only and vm._strip_dashdash(args.cmd) == []
    assert args.timeout == 900 and args.rwdir == []


def test_add_arguments_works_on_a_subparser():
    import argparse
    top = argparse.ArgumentParser(prog="ddtrack")
    sub = top.add_subparsers(dest="cmd0")
    hil = sub.add_parser("hil").add_subparsers(dest="cmd1")
    vm.add_arguments(hil.add_parser("vm"))
    args = top.parse_args(["hil", "vm", "--timeout", "7", "--", "sh", "-c", "exit 3"])
    assert args.timeout == 7 and vm._strip_dashdash(args.cmd) == ["sh", "-c", "exit 3"]


def test_cli_errors_are_one_line_and_exit_2(capsys, monkeypatch):
    assert vm.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ddtrack hil vm: error: no command given")
    assert len(err.strip().splitlines()) == 1

    def broken_setup(**kw):
        raise vm.VmError("apt-get install qemu-system-x86 failed (exit 100)")
    monkeypatch.setattr(vm, "setup", broken_setup)
    assert vm.main(["--", "true"]) == 2
    err = capsys.readouterr().err
    assert err == "ddtrack hil vm: error: apt-get install qemu-system-x86 failed (exit 100)\n"
    assert vm.main(["--timeout", "0", "--", "true"]) == 2
    assert "timeout" in capsys.readouterr().err


# --------------------------------------------------- quoting / command line
def test_command_line_quotes_each_argument():
    line = vm.command_line(TRICKY)
    assert shlex.split(line) == TRICKY


def test_command_line_round_trips_through_a_real_shell():
    args = TRICKY[3:]
    code = "import json, sys; print(json.dumps(sys.argv[1:]))"
    line = vm.command_line([sys.executable, "-c", code, *args])
    out = subprocess.run(["sh", "-c", line], stdout=subprocess.PIPE, text=True, check=True)
    assert json.loads(out.stdout) == args


def test_command_line_string_is_run_by_sh_c():
    assert vm.command_line("exit 7") == "sh -c 'exit 7'"
    assert subprocess.run(["sh", "-c", vm.command_line("echo x; exit 7")],
                          stdout=subprocess.DEVNULL).returncode == 7
    with pytest.raises(vm.VmError):
        vm.command_line([])
    with pytest.raises(vm.VmError):
        vm.command_line("  ")


def test_guest_env_selection():
    host = {"PATH": "/usr/bin", "PYTHONPATH": "/src", "HOME": "/root", "CI": "true",
            "DDTRACK_FOO": "1", "SSH_AUTH_SOCK": "/x", "SECRET_TOKEN": "no"}
    env = vm.guest_env({"EXTRA": "1", "MPLBACKEND": None, "CI": "false"}, host_env=host)
    assert env["PATH"] == "/usr/bin" and env["PYTHONPATH"] == "/src"
    assert env["HOME"] == "/root" and env["CI"] == "false" and env["EXTRA"] == "1"
    assert env["DDTRACK_FOO"] == "1" and env[vm.IN_VM_ENV] == "1"
    assert env["PYTHONUNBUFFERED"] == "1"
    assert "MPLBACKEND" not in env
    assert "SSH_AUTH_SOCK" not in env and "SECRET_TOKEN" not in env


def test_guest_env_puts_interpreter_before_pyenv_shims():
    env = vm.guest_env(host_env={"PATH": "/root/.pyenv/shims:/usr/bin"})
    assert env["PATH"] == os.path.dirname(sys.executable) + ":/root/.pyenv/shims:/usr/bin"
    assert vm.guest_env(host_env={"PATH": "/usr/bin"})["PATH"] == "/usr/bin"


def test_build_vng_argv():
    assets = vm.VmAssets(vmlinuz="/c/vmlinuz-6.1.0-58-amd64", kernel_version="6.1.0-58-amd64",
                         vng="/usr/bin/vng", cache_dir="/c")
    argv = vm.build_vng_argv(assets, script="/c/runs/r 1/run.sh",
                             rwdirs=["/c/runs/r 1", "/work", "/work/", "/data"],
                             memory="2G", cpus=1)
    assert argv[:3] == ["/usr/bin/vng", "-r", "/c/vmlinuz-6.1.0-58-amd64"]
    assert "--disable-kvm" in argv and "--verbose" not in argv
    assert argv[argv.index("--memory") + 1] == "2G"
    assert argv[argv.index("--cpus") + 1] == "1"
    rw = [argv[i + 1] for i, a in enumerate(argv) if a == "--rwdir"]
    assert rw == ["/c/runs/r 1", "/work", "/data"]
    assert argv[-2:] == ["--exec", "sh '/c/runs/r 1/run.sh'"]
    assert "--verbose" in vm.build_vng_argv(assets, script="/s", rwdirs=[], verbose=True)


def test_parse_apt_depends():
    text = "linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64\n"
    assert vm.parse_apt_depends(text) == "linux-image-6.1.0-58-amd64"
    assert vm.parse_apt_depends("linux-image-amd64\n") is None


# ------------------------------------------- the guest script, run on the host
def _fake_tools(tmp_path, modprobe_rc=0):
    """A bin dir with modprobe/ip stand-ins so the guest script runs here."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    for name, body in (("modprobe", f"echo 'modprobe: FATAL: Module vcan not found' >&2\n"
                                     f"exit {modprobe_rc}" if modprobe_rc else "exit 0"),
                       ("ip", 'echo "ip $*" >>"$FAKE_LOG"; [ "$1 $2" = "link show" ] && exit 1; exit 0')):
        p = bindir / name
        p.write_text("#!/bin/sh\n" + body + "\n")
        p.chmod(p.stat().st_mode | stat.S_IXUSR)
    return bindir


def _run_guest_script(tmp_path, cmd, *, cwd=None, modprobe_rc=0, env=None):
    ctl = tmp_path / "ctl"
    ctl.mkdir()
    bindir = _fake_tools(tmp_path, modprobe_rc)
    guest_env = {"PATH": f"{bindir}:{os.environ['PATH']}", "GREETING": "hello world"}
    guest_env.update(env or {})
    script = vm.build_guest_script(cmd, cwd=str(cwd or tmp_path), ctl=str(ctl), env=guest_env)
    (ctl / "run.sh").write_text(script)
    proc = subprocess.run(["sh", str(ctl / "run.sh")], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True,
                          env={"PATH": f"{bindir}:{os.environ['PATH']}",
                               "FAKE_LOG": str(tmp_path / "ip.log")})
    return proc, ctl


def test_guest_script_passes_exit_status_and_env(tmp_path):
    proc, ctl = _run_guest_script(tmp_path, ["sh", "-c", 'echo "$GREETING in $PWD"; exit 7'])
    assert proc.returncode == 7
    assert proc.stdout == f"hello world in {tmp_path}\n"
    assert (ctl / "rc").read_text().strip() == "7"
    assert (ctl / "ready").exists()
    assert vm.read_status(str(ctl), 7) == (7, None)
    log = (tmp_path / "ip.log").read_text()
    assert "ip link add dev vcan0 type vcan" in log and "ip link set up dev vcan0" in log


def test_guest_script_shell_string_with_exit_still_records_status(tmp_path):
    proc, ctl = _run_guest_script(tmp_path, "echo hi; exit 3")
    assert proc.returncode == 3 and proc.stdout == "hi\n"
    assert vm.read_status(str(ctl), None) == (3, None)


def test_guest_script_rc_file_wins_over_vng_status(tmp_path):
    proc, ctl = _run_guest_script(tmp_path, ["true"])
    # vng reports 255 when it cannot read its own status port: the rc file wins
    assert vm.read_status(str(ctl), 255) == (0, None)


def test_guest_script_vcan_failure(tmp_path):
    proc, ctl = _run_guest_script(tmp_path, ["true"], modprobe_rc=1)
    assert proc.returncode == vm.EXIT_VCAN_SETUP
    status, msg = vm.read_status(str(ctl), 255)
    assert status == vm.EXIT_VCAN_SETUP == 125
    assert msg == "could not bring up vcan0 in the VM: modprobe: FATAL: Module vcan not found"
    assert not (ctl / "ready").exists()


def test_guest_script_missing_cwd(tmp_path):
    proc, ctl = _run_guest_script(tmp_path, ["true"], cwd=tmp_path / "nope")
    assert proc.returncode == vm.EXIT_GUEST_CWD
    assert vm.read_status(str(ctl), 126)[0] == vm.EXIT_GUEST_CWD


def test_read_status_without_any_report(tmp_path):
    status, msg = vm.read_status(str(tmp_path), 255)
    assert status == vm.EXIT_NO_STATUS and "did not boot" in msg
    (tmp_path / "ready").write_text("9.1 8.0\n")
    status, msg = vm.read_status(str(tmp_path), 1)
    assert status == vm.EXIT_NO_STATUS and "before the command finished" in msg
    (tmp_path / "rc").write_text("garbage\n")
    assert vm.read_status(str(tmp_path), 1)[0] == vm.EXIT_NO_STATUS


# ------------------------------------------------------------- real VM boot
CAN_CHECK = textwrap.dedent("""
    import can
    data = bytes([0xde, 0xad, 0xbe, 0xef])
    with can.Bus(interface="socketcan", channel="vcan0") as rx, \\
         can.Bus(interface="socketcan", channel="vcan0") as tx:
        tx.send(can.Message(arbitration_id=0x123, data=data, is_extended_id=False))
        got = rx.recv(timeout=5)
    assert got is not None, "no frame received on vcan0"
    assert got.arbitration_id == 0x123 and bytes(got.data) == data, got
    print("python-can vcan0 frame ok")
""")


@pytest.mark.vmboot
@pytest.mark.skipif(os.environ.get("DDTRACK_VM_TESTS") != "1",
                    reason="boots a VM (~20 s); set DDTRACK_VM_TESTS=1")
@pytest.mark.skipif(os.environ.get(vm.IN_VM_ENV) == "1", reason="already inside the VM")
def test_vm_boot_exit_status_and_python_can(capsys):
    assets = vm.setup(quiet=True)
    # (a) exit status passthrough
    assert vm.run(["sh", "-c", "exit 7"], assets=assets, timeout=300) == 7
    # (b) python-can over vcan0, from the host's interpreter and site-packages
    try:
        import can  # noqa: F401
    except ImportError:
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "python-can"], check=True)
    capsys.readouterr()
    status = vm.run([sys.executable, "-c", CAN_CHECK], assets=assets, timeout=300)
    out = capsys.readouterr().out
    assert status == 0, out
    assert "python-can vcan0 frame ok" in out
