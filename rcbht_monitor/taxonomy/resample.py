"""Bringing a wrench stream to the task's sample period, by header stamp.

The taxonomy's constants assume its samples come every ``sample_period`` (HIRO: 5 ms): the
growing window adds 5 *samples* per step, and the gradient labels compare slopes of lines fitted
over such windows. An F/T sensor at 1 kHz would make every window 5x shorter in time and every
fitted slope noisier. So samples are grouped into *bins* of one period and each bin becomes
one sample: **the mean of its samples' values, at the mean of their stamps**.

Why the mean: it is the least-squares estimate of the signal over the bin (what the regression
segmenter fits anyway), it averages the sensor noise down by sqrt(samples per bin), it is
causal (a bin is done when a sample of a later bin arrives) and exact to reproduce offline.
Decimating (keeping one sample per bin) would keep the full noise; a low-pass filter would
delay every edge. Stamping a bin at its samples' mean time keeps the stamp and the value of
the same instant, so slopes are unbiased whatever the phase of the sensor clock.

Bins are ``[t0 + (j - 1/2) P, t0 + (j + 1/2) P)`` of integer nanoseconds from the first
sample ``t0`` of the trial (``P`` the period). What follows from that:

* a stream already at the period (one sample per bin, with jitter below P/2: the HIRO files)
  passes through **unchanged**, stamps and values;
* jitter only moves a sample between neighbouring bins; a bin of 4 or 6 samples at 1 kHz is
  still their mean;
* a gap leaves its bins empty: nothing is emitted for them (the segmenter fits lines in time,
  not in sample count, and a trial with a long gap is ended by the nodes' timeouts);
* a burst (many samples in one bin) is one sample, their mean;
* a sensor slower than the period (one sample every few bins) passes through unchanged: no
  sample is invented; the taxonomy's windows then span more time than its constants assume
  (:attr:`Resampler.gaps` counts such steps, so a node can warn);
* a state change breaks the bin that runs at that moment (:meth:`Resampler.break_bin`): the
  samples before it form a last (shorter) bin of the old state, and those after it join the
  *next* bin, the first of the new one (up to two periods long). So no sample of one state
  is averaged into another's, and the stream keeps the sample count a sensor at the period
  gives: a split bin counted as two would add a sample at every state change and shift every
  later growing window of the segmenter by one sample, which changes verdicts (docs/tasks.md,
  "Any sensor rate"). A second state change inside the same bin of the stream does add a
  bin (so no bin spans more than two periods).

Stamps must increase strictly and values be finite and in range (as the encoder requires);
a sample that is not is refused with :class:`~.encoder.EncoderInputError` before it touches a
bin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .encoder import MAX_ABS, EncoderInputError

Sample = tuple[int, list[float]]  # (stamp in ns, values)


class Resampler:
    """Bins a stream of ``(stamp_ns, values)`` to one sample per ``period_ns`` (see the
    module doc); :meth:`push` and :meth:`flush` return the bins that are done."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"sample period must be positive, got {period_ns} ns")
        self.period = int(period_ns)
        self.base: int | None = None  # the first sample's stamp: bins are counted from it
        self.last = -1  # the last accepted sample's stamp
        self.bin = 0  # index of the open bin
        self.count = 0  # samples in the open bin
        self.sum_t = 0  # their stamps (ns from base)
        self.sum_y: list[float] = []
        self.gaps = 0  # steps of more than one period between samples
        self.next_bin = 0  # the least bin index a sample may open (after a break: the next)

    def check(self, stamp_ns: int, values: Sequence[float]) -> list[float]:
        """The sample's values as floats.

        Raises:
            EncoderInputError: a stamp that does not increase, a non-finite or out-of-range
                value.
        """
        y = [float(v) for v in values]
        if stamp_ns > self.last and all(-MAX_ABS <= v <= MAX_ABS for v in y):
            return y  # the common case, one pass (NaN fails every comparison)
        if not all(math.isfinite(v) for v in y):
            raise EncoderInputError(f"non-finite sample at stamp {stamp_ns} ns: {y} (NaN/inf "
                                    "samples are rejected, never encoded)")
        if any(abs(v) > MAX_ABS for v in y):
            raise EncoderInputError(f"sample out of range at stamp {stamp_ns} ns: {y} (|value| "
                                    f"> {MAX_ABS:g}, no force/torque sensor reads that)")
        if stamp_ns <= self.last:
            raise EncoderInputError(f"sample stamp {stamp_ns} ns does not increase (last "
                                    f"{self.last} ns)")
        return y

    def push(self, stamp_ns: int, values: Sequence[float]) -> list[Sample]:
        """Add one sample; returns the bin it closes (if any). Raises as :meth:`check`."""
        y = self.check(stamp_ns, values)
        out: list[Sample] = []
        if self.base is None:
            self.base = stamp_ns
        rel = stamp_ns - self.base
        j = max(self._bin_of(rel), self.next_bin)
        if self.count and j != self.bin:
            out.append(self._close())
            if j > self.bin + 1:
                self.gaps += 1
        if self.count:
            self.count += 1
            self.sum_t += rel
            self.sum_y = [a + v for a, v in zip(self.sum_y, y)]
        else:
            self.bin, self.count, self.sum_t, self.sum_y = j, 1, rel, y
        self.last = stamp_ns
        return out

    def flush(self) -> list[Sample]:
        """Close the open bin (the end of the trial)."""
        return [self._close()] if self.count else []

    def break_bin(self) -> list[Sample]:
        """Close the open bin at a state change; the samples that would still fall in it
        open the next bin instead (see the module doc)."""
        if not self.count:
            return []
        # the bin after the last sample's own, not beyond: a second break in one bin adds one
        self.next_bin = self._bin_of(self.last - (self.base or 0)) + 1
        return [self._close()]

    def _bin_of(self, rel: int) -> int:
        """The bin a stamp ``rel`` ns after the first sample falls in."""
        return (rel + self.period // 2) // self.period

    def _close(self) -> Sample:
        n, base = self.count, self.base or 0
        self.count = 0
        if n == 1:  # one sample: itself, unchanged
            return base + self.sum_t, self.sum_y
        return base + self.sum_t // n, [v / n for v in self.sum_y]
