"""ProgressLine: an ETA from the recent step rate, the first step and halvings printed, no long silences.

A stand-in flow and a fake clock make the timings exact: a first step that
takes 56 s (the form compilation) followed by steps of 0.5 s must give
"left" = steps left x 0.5 s, not the 500+ s that the mean over the run since
its start (the estimate before) gives.
"""

from __future__ import annotations

import io
import types

import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

from granular_fem.fem import output  # noqa: E402


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def make_flow():
    comm = types.SimpleNamespace(rank=0)
    return types.SimpleNamespace(
        t=0.0,
        step_count=0,
        domain=types.SimpleNamespace(comm=comm),
        solver=types.SimpleNamespace(history=[1e-9]),
    )


def step(flow, clock, progress, dt, wall, halvings=0):
    clock.now += wall
    flow.t += dt
    flow.step_count += 1
    info = types.SimpleNamespace(
        dt=dt,
        elapsed=wall,
        newton_iterations=3,
        coupling_iterations=1,
        halvings=halvings,
        min_dissipation=0.0,
        roughness=0.0,
    )
    progress(flow, info)


def lines(stream):
    return stream.getvalue().splitlines()


def left(line):
    return float(line.split("left")[1].split()[0])


def test_eta_follows_the_recent_step_rate(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(output.time, "perf_counter", clock)
    stream = io.StringIO()
    progress = output.ProgressLine(100.0, every=5, stream=stream)
    flow = make_flow()
    step(flow, clock, progress, 1.0, 56.0)  # the first step compiles the forms
    assert len(lines(stream)) == 1  # printed at once, not after `every` steps
    for _ in range(9):
        step(flow, clock, progress, 1.0, 0.5)
    last = lines(stream)[-1]
    assert last.startswith("step    10")
    # 90 s of simulated time left at 2 simulated s per wall s; the old estimate gave 544 s
    assert left(last) == pytest.approx(45.0, rel=1e-12)
    assert progress.remaining(flow.t) == pytest.approx(45.0, rel=1e-12)


def test_a_halved_step_and_a_long_silence_print_a_line(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(output.time, "perf_counter", clock)
    stream = io.StringIO()
    progress = output.ProgressLine(100.0, every=50, stream=stream, max_silence=15.0)
    flow = make_flow()
    step(flow, clock, progress, 1.0, 1.0)
    n = len(lines(stream))
    clock.now += 30.0
    progress.halved(flow, 0.5, RuntimeError("Newton did not converge (DIVERGED_LINE_SEARCH)\nmore"))
    halved = lines(stream)[n]
    assert "step     2" in halved and "halved: retrying with dt 0.5" in halved
    assert "DIVERGED_LINE_SEARCH" in halved and "more" not in halved
    step(flow, clock, progress, 0.5, 40.0, halvings=1)  # 40 s after the last line: printed
    assert "halvings 1" in lines(stream)[-1]
    for _ in range(3):
        step(flow, clock, progress, 1.0, 1.0)  # quick steps between `every`: silent
    assert len(lines(stream)) == n + 2


def test_a_phase_without_steps_is_announced(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(output.time, "perf_counter", clock)
    stream = io.StringIO()
    progress = output.ProgressLine(10.0, stream=stream)
    clock.now = 12.5
    progress.phase("steady start")
    progress.phase("not on rank 1", comm=types.SimpleNamespace(rank=1))
    assert lines(stream) == ["steady start  elapsed    12.5 s"]


def test_quiet_prints_nothing_and_other_ranks_print_nothing(monkeypatch):
    stream = io.StringIO()
    flow = make_flow()
    clock = Clock()
    monkeypatch.setattr(output.time, "perf_counter", clock)
    quiet = output.ProgressLine(10.0, quiet=True, stream=stream)
    step(flow, clock, quiet, 1.0, 1.0)
    quiet.halved(flow, 0.5, RuntimeError("x"))
    quiet.phase("x")
    flow.domain.comm.rank = 1
    other = output.ProgressLine(10.0, stream=stream)
    step(flow, clock, other, 1.0, 1.0)
    assert stream.getvalue() == ""


def test_transient_flow_reports_its_halvings_to_the_progress_line():
    # a Newton failure injected into the first attempt: one halving, reported before the retry
    from granular_fem.fem.transient import TimeStepping, TransientError
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    flow = build_shear_channel(ShearChannel(r_g=0.5, ny=2, nx=1), TimeStepping(dt=0.1, t_end=0.2))
    seen = []
    calls = {"n": 0}

    def fail_once(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            from granular_fem.fem.solver import SolveError

            raise SolveError("injected Newton failure")
        return original(*args, **kwargs)

    original = flow._attempt
    flow._attempt = fail_once
    stream = io.StringIO()
    progress = output.ProgressLine(0.2, stream=stream)
    progress.halved = lambda f, dt, err: seen.append((f.t, dt, str(err)))
    try:
        flow.run(progress=progress)
    except TransientError:
        pytest.fail("the injected failure should be recovered by one halving")
    assert seen == [(0.0, 0.05, "injected Newton failure")]
    assert flow.history[0].halvings == 1
