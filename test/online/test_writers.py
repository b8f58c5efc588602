"""Telling the writers of one topic apart by their sequence numbers (online/writers.py)."""

from __future__ import annotations

import math

from rcbht_monitor.online.writers import Writers


def test_one_publisher_numbers_on():
    w = Writers()
    assert w.which(1) == (1, 0)
    assert w.which(2) == (1, 0)
    assert w.which(6) == (1, 3)  # 3 lost
    assert w.which(None) == (0, 0)  # no number: the latched history


def test_a_restarted_or_second_publisher_is_a_new_writer():
    w = Writers()
    for k in range(1, 1000):
        w.which(k)
    assert w.which(1)[0] == 2  # far behind the first: a new writer (no loss counted)
    assert w.which(995)[0] == 1  # within SLACK behind writer 1: its repeated message


def test_two_writers_told_apart_by_sequence_numbers():
    w = Writers()
    assert w.which(None) == (0, 0)
    a = [w.which(s, s) for s in range(1, 201)]
    assert {k for k, _ in a} == {1} and all(lost == 0 for _, lost in a)
    assert w.which(1, 300) == (2, 0)  # a second writer starts at 1
    assert w.which(203, 301) == (1, 2)  # the first goes on (two lost)
    assert w.which(2, 302) == (2, 0)
    assert w.which(200, 303) == (1, 0)  # a repeat of the first: its stamp is rejected


def test_a_message_stamped_before_a_writers_last_is_not_its_next():
    w = Writers()
    assert w.which(1, 100) == (1, 0)
    assert w.which(2, 50) == (2, 0)  # the next number, but published earlier: another writer
    assert w.which(3, 0) == (2, 0)  # an unknown stamp rules nothing out: the closest below


def test_a_jump_beyond_max_gap_opens_a_writer():
    w = Writers()
    w.which(1)
    assert w.which(1 + Writers.MAX_GAP) == (1, Writers.MAX_GAP - 1)  # lost, same writer
    assert w.which(2 + 2 * Writers.MAX_GAP) == (2, 0)


def test_silent_writers_are_forgotten(clock):
    w = Writers()
    w.which(1)
    assert w.wall(1) == clock.now and w.wall(7) == -math.inf
    clock.advance(0.5)
    w.which(1_000_000_000)  # a second writer, heard later
    clock.advance(0.8)
    assert w.forget(1.0) and list(w.last) == [2]  # only the one silent for 1.3 s
    assert not w.forget(1.0)
