# RCBHT taxonomy constants: every number the rule layers use, the same for every task. The
# values reproduce the original implementation (docs/taxonomy.md). A task's gradient thresholds,
# states and sample period are in its task file (tasks/*.yaml).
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
