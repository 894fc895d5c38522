"""The CPU-latency PM QoS request both loop nodes hold while they run."""

from __future__ import annotations

import argparse
import os
import pathlib

import pytest

from services.runtime._settings import CPU_LATENCY_DEVICE
from services.runtime.process import (
    CpuLatencyRequest,
    add_process_arguments,
    cpu_latency_request,
    read_cpu_latency_target,
)


def _device_or_skip() -> None:
    if not os.path.exists(CPU_LATENCY_DEVICE):
        pytest.skip(f"{CPU_LATENCY_DEVICE} does not exist (not Linux, or no PM QoS)")
    if not os.access(CPU_LATENCY_DEVICE, os.R_OK | os.W_OK):
        pytest.skip(f"{CPU_LATENCY_DEVICE} is not readable and writable here (not root)")


def test_request_of_zero_is_in_force_while_held_and_withdrawn_on_close() -> None:
    _device_or_skip()
    request = CpuLatencyRequest(0)
    with request:
        assert request.held and request.warning == ""
        # the target in force is the smallest request of all processes: ours, 0, bounds it
        assert read_cpu_latency_target() == 0
    assert not request.held and request._fd is None


def test_absent_device_gives_a_warning_and_no_request(tmp_path: pathlib.Path) -> None:
    missing = tmp_path / "no-such-device"
    with CpuLatencyRequest(0, missing) as request:
        assert not request.held
        assert str(missing) in request.warning and "not held" in request.warning
    assert not missing.exists()  # never created in its place


def test_a_refused_request_is_reported_in_one_line(tmp_path: pathlib.Path) -> None:
    # a folder cannot be opened for writing, whatever the user: the refusal path without root rights
    parser = argparse.ArgumentParser()
    add_process_arguments(parser.add_argument_group())
    lines: list[str] = []
    with cpu_latency_request(parser.parse_args([]), lines.append, tmp_path) as request:
        assert not request.held
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "\n" not in lines[0]


def test_the_option_turns_the_request_off() -> None:
    # the real device: were the option ignored, root would hold the request and the test fail
    parser = argparse.ArgumentParser()
    add_process_arguments(parser.add_argument_group())
    lines: list[str] = []
    args = parser.parse_args(["--no-cpu-latency-request"])
    with cpu_latency_request(args, lines.append, CPU_LATENCY_DEVICE) as request:
        assert not request.held
    assert lines == []
