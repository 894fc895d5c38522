"""Report assembly: MCAP round trip, metrics read back = metrics in memory, CLI smoke, plots, oracle."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest

from services import cli
from services.bus import Channel, drive_key
from services.control import metrics
from services.control.empsc import APPLIED_OUTPUTS, build_empsc_problem
from services.control.mpc import OnlineQP
from services.control.params import PAPER_A, RPM_PER_RAD_S
from services.control.scenarios import DRIVE_SEED, CheckedLaw, make_controller
from services.control.simulation import SimulationResult, run_scenario
from services.logger import McapSessionReader
from services.plants import PMSMDrive
from services.reports.report import build_report
from services.reports.runlog import SIM_DRIVE, read_run, write_run
from services.reports.summary import RunMetrics, run_metrics

#: Short runs keep the suite quick; the steady window is then the second half of the run.
SHORT_S = 0.6
SPEED_RPM = 1500.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ARRAYS = ("t", "omega_ref", "omega_m", "theta_e", "i_d", "i_q", "i_q_ref", "truth_t", "truth_theta_e",
          "truth_omega_m", "truth_tau_m", "truth_i_abc", "truth_i_dq")


def _run(controller: str = "pi", duration: float = SHORT_S, **load: float) -> SimulationResult:
    built = make_controller(controller)
    result = run_scenario(built.controller, PMSMDrive(seed=DRIVE_SEED), SPEED_RPM, duration, **load)
    result.config.update(controller_name=built.name, controller_label=built.label)
    return result


@pytest.fixture(scope="module")
def pi_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimulationResult, pathlib.Path]:
    result = _run()
    path = tmp_path_factory.mktemp("runs") / "pi.mcap"
    write_run(path, result, "pi")
    return result, path


def test_mcap_holds_the_live_channels_once_per_period(pi_run: tuple[SimulationResult, pathlib.Path]) -> None:
    result, path = pi_run
    counts = McapSessionReader(path).topic_counts()
    n = len(result.t)
    channels = (Channel.MEASUREMENT, Channel.COMMAND, Channel.TRUTH)
    assert counts == {drive_key(SIM_DRIVE, ch): n for ch in channels}
    assert McapSessionReader(path).sequence_gaps() == McapSessionReader(path).recorded_gaps()


def test_round_trip_is_exact(pi_run: tuple[SimulationResult, pathlib.Path]) -> None:
    result, path = pi_run
    back = read_run(path)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(back.result, name), getattr(result, name), err_msg=name)
    assert back.result.config == json.loads(json.dumps(result.config))
    assert back.controller_label == "pi"


def test_metrics_read_back_equal_metrics_in_memory(pi_run: tuple[SimulationResult, pathlib.Path]) -> None:
    result, path = pi_run
    assert run_metrics(read_run(path).result) == run_metrics(result)


def test_metrics_are_the_control_metrics_on_the_steady_half(
    pi_run: tuple[SimulationResult, pathlib.Path],
) -> None:
    """Known answer: the report's SR/TRF are services.control.metrics over [duration/2, duration)."""
    result, _ = pi_run
    m = run_metrics(result)
    assert (m.steady_from, m.steady_to) == pytest.approx((SHORT_S / 2, SHORT_S))
    w = metrics.steady_window(result.t, SHORT_S / 2, SHORT_S)
    wt = metrics.steady_window(result.truth_t, SHORT_S / 2, SHORT_S)
    assert m.SR == metrics.speed_ripple(result.omega_m[w])
    assert m.SR_true == metrics.speed_ripple(result.truth_omega_m[wt])
    assert m.TRF == metrics.torque_ripple_factor(result.truth_tau_m[wt])
    assert m.SR == pytest.approx(np.ptp(result.omega_m[w]) * RPM_PER_RAD_S)
    f_e = PAPER_A.p * result.omega_ref[0] / (2.0 * np.pi)
    assert m.THD == metrics.current_thd(result.truth_t[wt], result.truth_i_abc[wt, 0], f_e)
    assert m.speed_mean == pytest.approx(np.mean(result.omega_m[w]) * RPM_PER_RAD_S)
    assert m.load_dip is None and m.controller == "pi"


def test_load_is_cut_out_of_the_steady_window_and_measured(tmp_path: pathlib.Path) -> None:
    result = _run(duration=1.0, load_nm=0.1, load_from=0.7, load_to=0.9)
    m = run_metrics(result)
    path = write_run(tmp_path / "load.mcap", result, "pi")
    done = build_report([path], tmp_path / "report")
    assert done["metrics"][0] == run_metrics(result, label=m.label)
    assert all(p.read_bytes()[:8] == PNG_MAGIC for p in done["plots"]) and len(done["plots"]) == 4
    assert m.steady_to == 0.7 and m.steady_from == pytest.approx(0.35)
    # 0.1 Nm on a 125 Hz speed loop: a dip of several rpm, visible in both speeds
    assert m.load_dip > 1.0 and m.load_dip_true > 1.0
    assert math.isfinite(m.settling)


def test_oracle_agrees_with_itself_and_catches_a_wrong_law() -> None:
    problem = build_empsc_problem()
    sigma = np.array([0.0, 100.0, 90.0, 0.01, -0.5, 0.5])
    same = CheckedLaw(OnlineQP(problem), problem)
    z = same(sigma)
    assert z is not None and same.summary()["agree"] and same.summary()["worst_abs_diff"] < 1e-9

    def off_by_a_milliamp(s: np.ndarray) -> np.ndarray:
        return OnlineQP(problem)(s)[list(APPLIED_OUTPUTS)] + np.array([0.0, 1e-3])

    wrong = CheckedLaw(off_by_a_milliamp, problem)
    wrong(sigma)
    assert not wrong.summary()["agree"]
    assert wrong.summary()["worst_abs_diff"] == pytest.approx(1e-3, rel=1e-6)


def test_cli_simulate_and_report(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = []
    for controller in ("pi", "mpc-eso"):
        out = tmp_path / f"{controller}.mcap"
        assert cli.main(["simulate", "pmsm", "--controller", controller, "--speed", str(SPEED_RPM),
                         "--duration", str(SHORT_S), "--out", str(out)]) == 0
        runs.append(out)
    report_dir = tmp_path / "report"
    assert cli.main(["report", *map(str, runs), "--out", str(report_dir)]) == 0
    printed = capsys.readouterr().out
    assert "| pi 1500 rpm |" in printed and "| mpc-eso 1500 rpm |" in printed
    for name in ("speed", "torque", "iq", "spectrum"):
        png = report_dir / f"{name}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC
    saved = json.loads((report_dir / "metrics.json").read_text())["runs"]
    # the CLI's run is the in-memory run of the same seed: the same figures come back from the file
    expected = run_metrics(_run("pi"), label="pi 1500 rpm").to_dict()
    got = {k: v for k, v in saved[0].items() if k != "file"}
    assert got == json.loads(json.dumps(expected))


def test_report_labels_identical_runs_by_file(pi_run: tuple[SimulationResult, pathlib.Path],
                                              tmp_path: pathlib.Path) -> None:
    _, path = pi_run
    done = build_report([path, path], tmp_path, plots=False)
    labels = [m.label for m in done["metrics"]]
    assert labels[0] == labels[1] == f"pi {SPEED_RPM:g} rpm ({path.name})"
    assert all(isinstance(m, RunMetrics) for m in done["metrics"])


def test_a_session_without_run_config_is_reported_from_its_messages(
    pi_run: tuple[SimulationResult, pathlib.Path], tmp_path: pathlib.Path,
) -> None:
    """A live session has no run config: speed from the commands' omega_ref, name from their controller."""
    result, _ = pi_run
    path = write_run(tmp_path / "live.mcap", result, "paper-a-empsc@2", config={})
    (m,) = build_report([path], tmp_path / "report", plots=False)["metrics"]
    assert m.label == f"paper-a-empsc@2 {SPEED_RPM:g} rpm"
    assert m.duration == pytest.approx(SHORT_S) and m.SR == run_metrics(result).SR


def test_a_given_steady_window_replaces_the_default_and_leaves_the_step_alone() -> None:
    """The demo's window: SR/TRF/THD over exactly (start, end); step and load figures as by default."""
    result = _run(duration=1.0, load_nm=0.1, load_from=0.7, load_to=0.9)
    default, m = run_metrics(result), run_metrics(result, steady=(0.5, 0.7))
    assert (m.steady_from, m.steady_to) == (0.5, 0.7) != (default.steady_from, default.steady_to)
    w = metrics.steady_window(result.t, 0.5, 0.7)
    wt = metrics.steady_window(result.truth_t, 0.5, 0.7)
    assert m.SR == metrics.speed_ripple(result.omega_m[w])
    assert m.TRF == metrics.torque_ripple_factor(result.truth_tau_m[wt])
    f_e = PAPER_A.p * result.omega_ref[0] / (2.0 * np.pi)
    assert m.THD == metrics.current_thd(result.truth_t[wt], result.truth_i_abc[wt, 0], f_e)
    for name in ("overshoot", "overshoot_true", "settling", "load_dip", "load_dip_true", "load_recovery"):
        assert getattr(m, name) == getattr(default, name), name
