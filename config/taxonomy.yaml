# RCBHT taxonomy constants (HIRO side approach). Every number the layers use lives here.
# The values reproduce the original implementation (see docs/taxonomy.md).
axes: [Fx, Fy, Fz, Mx, My, Mz]

primitives:
  window: 5                 # samples added per growing-window step
  r2_threshold: 0.90        # a window fits while R^2 > this
  ss_cutoff: 1.0e-4         # SSres / SStot below this count as 0
  tie_tolerance: 1.0e-9     # |g - threshold| <= tol * threshold counts as equal
  merge_amp_ratio: [0.5, 2.0]   # duration clean-up: amplitude ratio window
  merge_dur_ratio: [0.2, 5.0]   # duration clean-up: absorb when outside

composites:
  pair_amp_ratio: [0.5, 2.0]    # pairing ratio test: amplitude window
  pair_dur_ratio: [0.2, 5.0]    # pairing ratio test: duration window
  cleanup_cycles: 4
  step: 0.002                   # time fudge of the 'a' run merge (s)
  step_offset: 0.001            # t2Start = t1End + this (s)
  adjust_similarity: 0.5        # sim() factor of the 'a' run merge
  duration_amp_ratio: [0.2, 5.0]
  duration_ratio: 5.0           # relabel / merge when a duration ratio > this (or < 1/this)
  contact_demotion: 0.1         # pc/nc -> i/d when amplitude < this * max amplitude
  adjust_merge: [0.5, 0.5]      # sim factors (amplitude, average) of a-i/a-d merges
  constant_merge: [1.5, 1.0]    # sim factors (amplitude, average) of i/d/k merges

behaviors:
  long_duration: 0.10           # an MC this long (s) sets the sticky "long" flag
  refinement_cycles: 5
  duration_amp_ratio: 5.0       # refinement pass 1 stops when the amplitude ratio > this
  duration_ratio: 5.0           # refinement pass 1 merges when a duration ratio > this
  push_pull_merge: [1.5, 1.0]   # PS/PL -> AL (both applied to the amplitude, as the original)
  align_push_merge: [0.5, 1.0]  # AL/SH -> PS/PL into AL (amplitude, average)
  fixed_merge: [0.75, 0.75]     # PS/PL/AL/SH <-> FX into FX (amplitude, average)

# Gradient thresholds per axis: [pimp, bpos, mpos, spos]; the negative labels mirror them.
profiles:
  reference:
    description: >-
      The original rule: forces use 70/46/23/1; a moment axis uses 70/46/23/1 when its
      "domain" over the whole trial (|1.02*y4| + |0.98*x4|, y4/x4 the 4th largest/smallest
      sample) is >= 1.9, else the /10 scale. Needs the whole trial: offline only.
    thresholds:
      Fx: [70, 46, 23, 1]
      Fy: [70, 46, 23, 1]
      Fz: [70, 46, 23, 1]
      Mx: [70, 46, 23, 1]
      My: [70, 46, 23, 1]
      Mz: [70, 46, 23, 1]
    domain_switch:
      axes: [Mx, My, Mz]
      below: 1.9
      scale: 0.1
      order_statistic: 4
      margins: [1.02, 0.98]
  online:
    description: >-
      Causal fixed thresholds: forces 70/46/23/1, moments 7/4.6/2.3/0.1 (the scale the
      reference rule picks for most trials of the dev data, see docs/taxonomy.md, "Profiles").
    thresholds:
      Fx: [70, 46, 23, 1]
      Fy: [70, 46, 23, 1]
      Fz: [70, 46, 23, 1]
      Mx: [7, 4.6, 2.3, 0.1]
      My: [7, 4.6, 2.3, 0.1]
      Mz: [7, 4.6, 2.3, 0.1]

default_profile: online
