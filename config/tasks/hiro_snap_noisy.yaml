# The HIRO snap (hiro_snap.yaml) as a sensor with noise on every sample records it, e.g. at
# 1 kHz or 500 Hz with 0.02 N / 0.002 N·m per sample: the same states, period and topics,
# the online thresholds, and a noise floor in the segmenter (docs/tasks.md, "A noisy sensor:
# the noise floor"). test/taxonomy/test_noise_floor.py checks that it differs from
# hiro_snap.yaml in its name and the noise floor only.
schema: rcbht.task/1
name: hiro_snap_noisy
description: >-
  HIRO robot, right arm, side approach of a cantilever snap, with a noisy wrist F/T sensor
  faster than the 200 Hz task period; four controller states.

states: [approach, rotation, insertion, mating]
end_states: [end, idle]
sample_period: 0.005
topics:
  wrench: wrench
  state: controller_state
idle_timeout: 1.0

default_profile: noisy
profiles:
  noisy:
    description: >-
      The hiro_snap online thresholds with a noise floor: a segmenter window whose line fits
      its samples to within 0.03 N (forces) or 0.003 N·m (moments) RMS is a perfect fit, so
      noise does not cut quiet stretches into short segments. On a quiet sensor it also
      merges what lies below the floor: HIRO's own 200 Hz sensor stays on hiro_snap.yaml.
    thresholds:
      Fx: [70, 46, 23, 1]
      Fy: [70, 46, 23, 1]
      Fz: [70, 46, 23, 1]
      Mx: [7, 4.6, 2.3, 0.1]
      My: [7, 4.6, 2.3, 0.1]
      Mz: [7, 4.6, 2.3, 0.1]
    # per axis, in the axis's units (N, N·m): about 3 times the noise sd of one sample once
    # averaged to the sample period (0.02 N per sample at 1 kHz: 0.009 N per 5 ms)
    noise_floor: {Fx: 0.03, Fy: 0.03, Fz: 0.03, Mx: 0.003, My: 0.003, Mz: 0.003}
