"""io/progress: the bar's lines on a clock the test sets (``time.monotonic`` replaced), each
against the text worked out by hand: the delay, the 0.1 s between draws, the fraction, the
rate in thousands of messages per second, the time left, and the closing line."""

from __future__ import annotations

import io

import pytest

from casadi_calib.io import progress
from casadi_calib.io.progress import Progress


class _Clock:
    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def test_the_bar_draws_after_its_delay_at_most_every_tenth_of_a_second(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """100,000 messages from t = 100 s: at 100.5 s nothing (the 1 s delay); at 102 s 40,000
    done: 20k msg/s, 40 % (12 of 30 marks), 60,000 / 20,000 = 3.0 s left; at 102.05 s nothing
    (0.05 s since the last draw); at 102.2 s 50,000: 22.7k msg/s, 50 % (15 marks), 2.2 s
    left; closed at 103 s with all done: 33k msg/s, 100 %, 0.0 s left, and a newline."""
    clock = _Clock(100.0)
    monkeypatch.setattr(progress.time, "monotonic", clock)
    out = io.StringIO()
    bar = Progress(100_000, "reading rec.bag", enabled=True, stream=out)
    clock.now = 100.5
    bar.update(10_000)
    assert out.getvalue() == ""
    clock.now = 102.0
    bar.update(40_000)
    first = ("\rreading rec.bag [" + "#" * 12 + "-" * 18 + "]  40.0% 40000/100000 msgs 20k msg/s "
             "2.0 s elapsed, 3.0 s left")
    assert out.getvalue() == first
    clock.now = 102.05
    bar.update(45_000)
    assert out.getvalue() == first
    clock.now = 102.2
    bar.update(50_000)
    second = ("\rreading rec.bag [" + "#" * 15 + "-" * 15 + "]  50.0% 50000/100000 msgs 23k "
              "msg/s 2.2 s elapsed, 2.2 s left")
    assert out.getvalue() == first + second
    clock.now = 103.0
    bar.close(100_000)
    last = ("\rreading rec.bag [" + "#" * 30 + "] 100.0% 100000/100000 msgs 33k msg/s 3.0 s "
            "elapsed, 0.0 s left\n")
    assert out.getvalue() == first + second + last


def test_more_than_the_total_or_no_total_and_a_bar_never_drawn(
        monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock(0.0)
    monkeypatch.setattr(progress.time, "monotonic", clock)
    out = io.StringIO()
    bar = Progress(-5, "x", enabled=True, delay_s=0.0, stream=out)  # no total: 0 %
    assert bar.total == 0
    clock.now = 2.0
    bar.update(4000)
    assert out.getvalue() == "\rx [" + "-" * 30 + "]   0.0% 4000/0 msgs 2k msg/s 2.0 s elapsed, " \
                             "0.0 s left"
    out = io.StringIO()
    bar = Progress(1000, "x", enabled=True, delay_s=0.0, stream=out)
    clock.now = 4.0
    bar.update(3000)  # more than announced: the bar stays full
    assert out.getvalue().startswith("\rx [" + "#" * 30 + "] 100.0% 3000/1000 msgs")
    quiet = io.StringIO()
    Progress(10, "x", enabled=True, delay_s=60.0, stream=quiet).close(10)  # never drawn
    off = Progress(10, "x", enabled=False, delay_s=0.0, stream=quiet)
    clock.now = 10.0
    off.update(5)
    off.close(10)
    assert quiet.getvalue() == ""


def test_rates_and_times_left_at_the_edges(monkeypatch: pytest.MonkeyPatch) -> None:
    """A draw at the bar's first instant (elapsed 0: rate 0, nothing left to estimate); a rate
    below one message per second (1 in 2 s: 9 / 0.5 = 18.0 s left); a rate of 1,500 msg/s
    within the first second ("2k", 74,250 / 1,500 = 49.5 s left); the default delay of 1 s
    (drawn at 1.5 s: 2,000 msg/s, 3 %, 1 mark, 97,000 / 2,000 = 48.5 s left)."""
    clock = _Clock(1.05)
    monkeypatch.setattr(progress.time, "monotonic", clock)
    out = io.StringIO()
    bar = Progress(10, "x", enabled=True, delay_s=0.0, stream=out)
    bar.update(0)
    first = "\rx [" + "-" * 30 + "]   0.0% 0/10 msgs 0k msg/s 0.0 s elapsed, 0.0 s left"
    assert out.getvalue() == first
    clock.now = 3.05
    bar.update(1)
    assert out.getvalue() == first + ("\rx [" + "#" * 3 + "-" * 27 + "]  10.0% 1/10 msgs 0k "
                                      "msg/s 2.0 s elapsed, 18.0 s left")
    clock.now = 20.0
    out = io.StringIO()
    bar = Progress(75_000, "y", enabled=True, delay_s=0.0, stream=out)
    clock.now = 20.5
    bar.update(1500 // 2)
    assert out.getvalue() == ("\ry [" + "-" * 30 + "]   1.0% 750/75000 msgs 2k msg/s 0.5 s "
                              "elapsed, 49.5 s left")
    clock.now = 30.0
    out = io.StringIO()
    bar = Progress(100_000, "z", enabled=True, stream=out)
    clock.now = 31.5
    bar.update(3000)
    assert out.getvalue() == ("\rz [" + "#" + "-" * 29 + "]   3.0% 3000/100000 msgs 2k msg/s "
                              "1.5 s elapsed, 48.5 s left")
