"""serve-hand and bridge on the command line: bad input refused by flag before any scene, clean
shutdown on SIGTERM, one process per finger."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import h5py
from bridge_cases import GRIP as GRIP_SCENE
from bridge_cases import serving

from fingers_marl.bridge import read_log
from fingers_marl.cli import main

PIN = ["--task", "pin", "--hand", "allegro", "--fingers", "1", "--object", "box"]
GRIP = [f"--{k}={v}" for k, v in GRIP_SCENE.items()]
HOLD = ["--controller", "hold"]
#: how long a test waits for a subprocess's line or end before it fails (a scene build takes seconds)
WAIT_S = 120


def refused(argv, capsys, *expected):
    assert main(argv) == 2
    err = capsys.readouterr().err
    for text in expected:
        assert text in err, (text, err)
    assert "Traceback" not in err


def test_serve_hand_refuses_a_busy_port_a_foreign_address_and_remote_serving_without_flag_and_key(
        capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("FINGERS_MARL_BRIDGE_KEY", raising=False)
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    refused(["serve-hand", *PIN, "--address", f"127.0.0.1:{port}"], capsys, "argument --address", "in use")
    busy.close()
    refused(["serve-hand", *PIN, "--address", "192.0.2.7:6000"], capsys, "argument --address", "cannot serve")
    refused(["serve-hand", *PIN, "--address", "0.0.0.0:0"], capsys, "--address 0.0.0.0:0", "--allow-remote")
    refused(["serve-hand", *PIN, "--address", "0.0.0.0:0", "--allow-remote"], capsys, "no key is set",
            "FINGERS_MARL_BRIDGE_KEY")
    (tmp_path / "short.key").write_text("short")
    refused(["serve-hand", *PIN, "--key-file", str(tmp_path / "short.key")], capsys, "argument --key-file",
            "at least 16")
    refused(["serve-hand", *PIN, "--drop-frames", "ring:0.1"], capsys, "argument --drop-frames", "'ring'")
    refused(["serve-hand", *PIN, "--drop-frames", "index:2"], capsys, "argument --drop-frames", "[0, 1]")
    refused(["serve-hand", *PIN, "--stick-channel", "index:e99"], capsys,
            "argument --stick-channel index:e99", "'e99'", "a channel name")
    refused(["serve-hand", *PIN, "--clients", "0"], capsys, "--clients", "'0'")


def test_bridge_refuses_corrupt_truncated_and_foreign_logs_a_missing_server_and_bad_maps(capsys, tmp_path):
    assert main(["bridge", *PIN, *HOLD, "--frames", "20", "--log", str(tmp_path / "good.h5")]) == 0
    capsys.readouterr()
    good = (tmp_path / "good.h5").read_bytes()
    (tmp_path / "truncated.h5").write_bytes(good[: len(good) // 2])
    (tmp_path / "corrupt.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 8)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["data"] = [1, 2, 3]
    out = ["--log", str(tmp_path / "again.h5"), *HOLD]
    for name in ("truncated", "corrupt"):
        refused(["bridge", "--replay", str(tmp_path / f"{name}.h5"), *out], capsys, "corrupt or truncated")
    refused(["bridge", "--replay", str(tmp_path / "other.h5"), *out], capsys, "not a bridge log")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    refused(["bridge", "--connect", f"127.0.0.1:{port}", "--timeout", "0.5", *out], capsys,
            "argument --connect", "no hand server answers", "serve-hand")
    (tmp_path / "map.toml").write_text('[drivers.hand]\naddress = "127.0.0.1:6000"\n'
                                       '[agents.a]\ndriver = "arm"\nfinger = "index"\n')
    refused(["bridge", "--map", str(tmp_path / "map.toml"), *out], capsys, "argument --map", "driver 'arm'")
    (tmp_path / "bad.toml").write_text("[drivers\n")
    refused(["bridge", "--map", str(tmp_path / "bad.toml"), *out], capsys, "argument --map",
            "not a readable TOML")
    refused(["bridge", "--replay", str(tmp_path / "good.h5"), "--processes", *out], capsys,
            "argument --processes")


def _line(process, text):
    """Read ``process``'s stdout up to a line holding ``text``."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if text in line:
            return line
        assert line or process.poll() is None, process.stderr.read()
    raise AssertionError(f"no line with {text!r}")


def test_sigterm_ends_bridge_and_serve_hand_cleanly_the_log_readable(tmp_path):
    cli = [sys.executable, "-m", "fingers_marl.cli"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    server = subprocess.Popen([*cli, "serve-hand", *PIN, "--address", "127.0.0.1:0"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env)
    address = _line(server, "serving").split(" on ")[-1].strip()
    log = tmp_path / "run.h5"
    client = subprocess.Popen([*cli, "bridge", "--connect", address, *HOLD, "--frames", "1000000", "--log",
                               str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + WAIT_S
    while not log.exists() and time.monotonic() < deadline:  # the run has begun once its log exists
        time.sleep(0.1)
    client.send_signal(signal.SIGTERM)
    out, err = client.communicate(timeout=WAIT_S)
    assert client.returncode == 130, err
    report = json.loads(out.strip().splitlines()[-1])
    assert report["stopped_by"] == "interrupted"
    assert read_log(log)["report"]["frames"] == report["frames"] == len(read_log(log)["time_s"])
    server.send_signal(signal.SIGTERM)
    _, err = server.communicate(timeout=WAIT_S)
    assert server.returncode == 0 and "shutting down" in err and "Traceback" not in err


def test_bridge_processes_runs_one_process_per_finger_each_with_its_own_log(tmp_path, capsys):
    data = ["--data-dir", str(tmp_path)]
    assert main(["bridge", *GRIP, *HOLD, "--frames", "30", "--processes", *data]) == 0
    results = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(results) == {"hand/thumb", "hand/index", "hand/middle"}
    for agent, result in results.items():
        assert result["report"]["frames"] == 30 and result["report"]["stopped_by"] == "frames"
        log = read_log(result["report"]["log_path"])
        assert set(log["drivers"]["hand"]) == {agent.split("/")[1]}  # its finger, nothing of the others


def test_a_map_file_assigns_agents_to_served_fingers_in_one_process_or_one_each(tmp_path, capsys):
    with serving(GRIP_SCENE) as server:
        host, port = server.address
        (tmp_path / "map.toml").write_text(
            f'[drivers.right]\naddress = "{host}:{port}"\n'
            '[agents.right_thumb]\ndriver = "right"\nfinger = "thumb"\n'
            '[agents.right_index]\ndriver = "right"\nfinger = "index"\ncontroller = "pressure"\n')
        common = ["--map", str(tmp_path / "map.toml"), *HOLD, "--frames", "10", "--data-dir", str(tmp_path)]
        assert main(["bridge", *common, "--log", str(tmp_path / "one.h5")]) == 0
        report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert main(["bridge", *common, "--processes", "--log", str(tmp_path / "each")]) == 0
        results = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["frames"] == 10
    assert read_log(tmp_path / "one.h5")["finger_map"] == {
        "right_thumb": ["right", "thumb"], "right_index": ["right", "index"]}
    assert {a: r["finger"] for a, r in results.items()} == {"right_thumb": "thumb", "right_index": "index"}
    assert all(r["report"]["frames"] == 10 for r in results.values())


def test_the_bridge_log_is_taken_off_and_its_file_closed_when_the_command_ends(tmp_path):
    import logging

    from fingers_marl.cli import _bridge_log

    log = logging.getLogger("fingers_marl.bridge")
    before = (list(log.handlers), log.level)
    for run in range(2):  # a command run twice from Python logs each line once
        with _bridge_log(str(tmp_path / "serve.log")):
            log.info("client %d connected", run)
        assert (list(log.handlers), log.level) == before
    lines = (tmp_path / "serve.log").read_text().splitlines()
    assert [line.split(" INFO ")[1] for line in lines] == ["client 0 connected", "client 1 connected"]
