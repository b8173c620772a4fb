"""`--device cuda` without a CUDA device: eval and studio exit 2 at once, saying why."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import torch

from studio import cli

MESSAGE = "--device cuda: no CUDA device (torch.cuda.is_available() is False)"
COMMANDS = {
    "eval": ["eval", "--task", "single_pick", "--trials", "1", "--device", "cuda"],
    "studio": ["studio", "--port", "0", "--device", "cuda"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_cuda_without_a_device_fails_before_any_work(command, monkeypatch, capsys, tmp_path):
    """Whatever this machine has: with no CUDA device reported, the command never starts."""
    from studio.app import command as studio_command
    from studio.eval import command as eval_command

    def started(*args, **kwargs):
        raise AssertionError("the command started its work")

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(eval_command, "main", started)
    monkeypatch.setattr(studio_command, "main", started)
    argv = ["--data-dir", str(tmp_path), *COMMANDS[command]]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err.strip() == f"omniguide {command}: {MESSAGE}"
    assert list(tmp_path.iterdir()) == []  # no results folder, no session


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_cuda_on_this_machine_exits_2_quickly(command, tmp_path):
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "studio.cli", "--data-dir", str(tmp_path), *COMMANDS[command]],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert f"omniguide {command}: {MESSAGE}" in done.stderr
    assert time.perf_counter() - start < 20  # the import of torch, no episode, no server
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_the_device_option_is_listed_with_its_default(command):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    device = next(a for a in sub._actions if a.dest == "device")
    assert device.choices == ["cpu", "cuda"] and device.default == "cpu"
