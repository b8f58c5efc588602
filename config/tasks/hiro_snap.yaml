# The HIRO side-approach cantilever snap (the thesis's task), the default task.
# A task file holds everything that is particular to one robot, sensor and assembly; copy it
# for your own task and change what differs (README, "Your own task"; docs/tasks.md).
schema: rcbht.task/1
name: hiro_snap
description: >-
  HIRO robot, right arm, side approach of a cantilever snap (Rojas et al.): JR3 wrist F/T
  sensor at 200 Hz, four controller states.

# The controller's states, in the order a trial runs through them (any strings, at least
# one). Each gets a verdict when it ends; so does the whole trial ("end").
states: [approach, rotation, insertion, mating]
# State messages that end a trial (not a state of their own).
end_states: [end, idle]

# The taxonomy's sample period (s): the segmenter brings the wrench stream to this period
# (the mean of each period's samples; a stream already at it passes unchanged).
sample_period: 0.005

# Default input topic names (relative: namespaces and remapping apply).
topics:
  wrench: wrench              # geometry_msgs/msg/WrenchStamped
  state: controller_state     # std_msgs/msg/String, one message per state change

# A trial in a bag (or the recorder) also ends after this long (s of message time) without a
# wrench sample.
idle_timeout: 1.0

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
