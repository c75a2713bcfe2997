"""The course's run sizes: the short-run switch picks the small ones, every size is checked."""
import dataclasses

import pytest

from pandas_nb.course import FULL, SHORT, CourseSizes, course_sizes, fast_mode


def test_switch_reads_the_environment(monkeypatch):
    monkeypatch.delenv("PANDAS_NB_FAST", raising=False)
    assert not fast_mode() and course_sizes() is FULL
    for value, fast in (("1", True), ("yes", True), ("0", False), ("", False)):
        monkeypatch.setenv("PANDAS_NB_FAST", value)
        assert fast_mode() is fast
        assert course_sizes() is (SHORT if fast else FULL)
    monkeypatch.setenv("PANDAS_NB_FAST", "1")
    assert course_sizes(fast=False) is FULL and course_sizes(fast=True) is SHORT


def test_short_runs_are_smaller_in_every_size():
    for f in dataclasses.fields(CourseSizes):
        if f.name == "student_goal":                 # a bound, not a size: the short runs' is looser
            assert 0 < FULL.student_goal <= SHORT.student_goal <= 1
            continue
        assert 1 <= getattr(SHORT, f.name) <= getattr(FULL, f.name), f.name
    assert SHORT.train_steps * 10 <= FULL.train_steps and SHORT.code_poses * 5 <= FULL.code_poses


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="train_steps must be a positive integer"):
        dataclasses.replace(FULL, train_steps=0)
    with pytest.raises(ValueError, match="player_steps must be >= 2"):
        dataclasses.replace(FULL, player_steps=1)
    with pytest.raises(ValueError, match="3 per identity"):
        dataclasses.replace(FULL, identities=4, identity_poses=8)


def test_expect_passes_within_its_tolerance_and_says_what_failed():
    from pandas_nb.course import expect

    expect(1.004, near=1.0, rel=0.005, what="a ratio")
    expect([0.1, 0.2], below=0.3, above=0.0, what="errors")
    expect(2.0, near=2.05, abs=0.1, what="a slope")
    with pytest.raises(AssertionError, match=r"expected a ratio to be within 0.005 of 1, got 1.01"):
        expect(1.01, near=1.0, rel=0.005, what="a ratio")
    with pytest.raises(AssertionError, match=r"expected errors to be below 0.3, got \[0.1 0.4\]"):
        expect([0.1, 0.4], below=0.3, what="errors")
    with pytest.raises(AssertionError, match="to be below -2 and above 0, got -1"):
        expect(-1.0, above=0.0, below=-2.0)
    with pytest.raises(AssertionError, match="finite"):
        expect(float("nan"), below=1.0, what="the loss")
    with pytest.raises(ValueError, match="tolerance"):
        expect(1.0, near=1.0)
    with pytest.raises(ValueError, match="near="):
        expect(1.0)
