"""Bad input on the command line: every command refuses it before any work, with exit code 2 and a
message naming the flag as typed, the value and what is allowed (issue 17, "Bad input on the
command line"). No test here builds a scene: the commands' scene and trial functions are replaced by
ones that fail the test if called."""

from __future__ import annotations

import socket

import pytest

from fingers_marl import cli
from fingers_marl.cli import main

#: what a message says is allowed, in one of these words
ALLOWED = ("must be", "choose from", "choose one of", "choose a count", "needs", "give ", "the finger counts",
           "uses exactly", "start ")


@pytest.fixture(autouse=True)
def no_scene(monkeypatch):
    """Any scene built, trial run or hand driven fails the test."""
    def refuse(*args, **kwargs):
        raise AssertionError("a scene was built for bad input")

    import fingers_marl.demo
    import fingers_marl.evaluation.sweep
    import fingers_marl.evaluation.trial_media
    import fingers_marl.fingers_env

    monkeypatch.setattr(fingers_marl.demo, "run_demo", refuse)
    monkeypatch.setattr(fingers_marl.evaluation.trial_media, "record_trial", refuse)
    monkeypatch.setattr(fingers_marl.evaluation.sweep, "run_trial", refuse)
    monkeypatch.setattr(fingers_marl.fingers_env.FingersEnv, "__init__", refuse)
    monkeypatch.setattr(cli, "_sim_driver", refuse)


def refused(argv, capsys, *expected: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for text in expected:
        assert text in err, (text, err)
    assert any(word in err for word in ALLOWED), err
    return err


@pytest.mark.parametrize("seconds", ["0", "-1", "nan", "inf", "soon"])
def test_demo_and_trial_refuse_seconds_that_are_not_a_finite_positive_number(seconds, capsys):
    for command in ("demo", "trial"):
        refused([command, "--seconds", seconds], capsys, "--seconds", repr(seconds), "finite number > 0")


@pytest.mark.parametrize(("argv", "flag", "value"), [
    (["--fingers", "0"], "--fingers", "0"),
    (["--fingers", "6"], "--fingers", "6"),
    (["--seeds", "0"], "--seeds", "'0'"),
    (["--human", "stampede"], "--human", "'stampede'"),
    (["--controller", "telepathy"], "--controller", "'telepathy'"),
    (["--hand", "octopus"], "--hand", "'octopus'"),
    (["--seconds", "-1"], "--seconds", "'-1'"),
    (["--workers", "0"], "--workers", "'0'"),
    (["--backend", "slurm"], "--backend", "'slurm'"),
    (["--backend", "ray", "--address", "head:70000"], "--address", "'head:70000'"),
    (["--address", "head:6379"], "--address", "'head:6379'"),
    (["--hand", "allegro", "--fingers", "5"], "--fingers", "5"),
])
def test_stabilize_refuses_bad_flags_by_name(argv, flag, value, capsys, tmp_path):
    err = refused(["stabilize", "--data-dir", str(tmp_path), *argv], capsys, flag, value)
    assert "settle_window_s" not in err
    assert not (tmp_path / "stabilize").exists()


def test_stabilize_without_trained_models_refuses_to_start(capsys, tmp_path):
    refused(["stabilize", "--data-dir", str(tmp_path), "--quick"], capsys, "'slip' needs a trained model",
            "fingers-marl train")
    assert not (tmp_path / "stabilize").exists()


def test_stabilize_on_ray_without_ray_says_how_to_install_it(capsys, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)
    refused(["stabilize", "--data-dir", str(tmp_path), "--backend", "ray"], capsys, "--backend",
            "fingers-marl[ray]")


@pytest.mark.parametrize(("argv", "expected"), [
    (["env", "--steps", "-3"], ("--steps", "'-3'", ">= 1")),
    (["env", "--steps", "0"], ("--steps", "'0'")),
    (["env", "--seed", "-1"], ("--seed", "'-1'", ">= 0")),
    (["env", "--hand", "allegro", "--fingers", "5"], ("--fingers 5", "fingers=5")),
    (["env", "--task", "joint_hold", "--hand", "allegro", "--fingers", "1"], ("--task joint_hold",)),
    (["demo", "--hand", "allegro", "--fingers", "5"], ("--fingers 5",)),
    (["demo", "--object", "anvil"], ("--object", "'anvil'")),
    (["trial", "--human", "stampede"], ("--human", "'stampede'")),
    (["trial", "--fingers", "6"], ("--fingers", "6")),
    (["describe", "octopus"], ("hand", "'octopus'")),
    (["collect", "--seed", "-1"], ("--seed", "'-1'")),
    (["collect", "--hand", "pa10"], ("--hand", "'pa10'")),
    (["train", "--tau-f", "-1"], ("--tau-f", "'-1'")),
    (["train", "--tau-h", "0"], ("--tau-h", "'0'")),
    (["train", "--features", "vibes"], ("--features", "'vibes'")),
    (["train", "--classifier", "spectral"], ("--classifier", "'spectral' needs --features pac_band")),
    (["train", "--features", "raw", "--tau-h", "3"], ("--features raw --tau-h 3", "tau_h_frames=3")),
    (["reproduce", "--seed", "-2"], ("--seed", "'-2'")),
    (["serve-hand", "--address", "127.0.0.1:70000"], ("--address", "'127.0.0.1:70000'", "0..65535")),
    (["serve-hand", "--address", "localhost"], ("--address", "'localhost'", "HOST:PORT")),
    (["serve-hand", "--clients", "0"], ("--clients", "'0'")),
    (["serve-hand", "--hand", "allegro", "--fingers", "5"], ("--fingers 5",)),
    (["bridge", "--connect", "127.0.0.1:70000"], ("--connect", "'127.0.0.1:70000'", "1..65535")),
    (["bridge", "--connect", "127.0.0.1:0"], ("--connect", "'127.0.0.1:0'")),
    (["bridge", "--frames", "0"], ("--frames", "'0'")),
    (["bridge", "--replay", "no-such-log.h5"], ("--replay", "'no-such-log.h5'", "not a file")),
])
def test_every_command_names_the_flag_the_value_and_what_is_allowed(argv, expected, capsys, tmp_path):
    data = [] if argv[0] in ("describe",) else ["--data-dir", str(tmp_path)]
    refused([*argv, *data] if argv[0] not in ("demo", "env", "serve-hand") else argv, capsys, *expected)


def test_trial_and_bridge_without_trained_models_refuse_before_the_scene(capsys, tmp_path):
    for command in ("trial", "bridge"):
        refused([command, "--data-dir", str(tmp_path)], capsys, "--controller slip", "fingers-marl train")


def test_bridge_refuses_to_overwrite_a_log_unless_told(capsys, tmp_path):
    log = tmp_path / "run.h5"
    log.write_bytes(b"")
    refused(["bridge", "--controller", "hold", "--log", str(log), "--data-dir", str(tmp_path)], capsys,
            "--log", "--overwrite")


def test_serve_hand_refuses_a_busy_port_before_building_the_hand(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        refused(["serve-hand", "--address", f"127.0.0.1:{port}"], capsys, "--address",
                f"127.0.0.1:{port}", "cannot serve")


def test_bridge_names_the_address_where_no_hand_server_answers(capsys, tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]  # closed again below: nobody listens there
    refused(["bridge", "--connect", f"127.0.0.1:{port}", "--controller", "hold", "--data-dir", str(tmp_path)],
            capsys, "--connect",
            "no hand server answers", "serve-hand")


def test_help_still_exits_zero(capsys):
    assert main(["stabilize", "--help"]) == 0
    assert "--workers" in capsys.readouterr().out
