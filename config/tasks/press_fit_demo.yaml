# A synthetic demonstration task, unlike HIRO: three states named otherwise, a 1 kHz sensor,
# forces and moments ten times larger. `rcbht demo-task DIR` writes this file, bags of its
# trials and their labels into DIR (README, "Your own task"). Copy it as the start of your own.
schema: rcbht.task/1
name: press_fit_demo
description: >-
  Synthetic press fit: the gripper reaches the part, presses it in (a force spike and a
  drop when it seats) and lets go. Failures jam while pressing and never get to Release.

states: [Reach, PressFit, Release]
end_states: [Done, Abort]

# the taxonomy's period; the 1 kHz sensor stream is averaged to it
sample_period: 0.005

topics:
  wrench: ft/wrench
  state: cell/state

idle_timeout: 1.0

default_profile: online
profiles:
  online:
    description: >-
      The HIRO online thresholds scaled with the forces: forces 700/460/230/10 N/s, moments
      70/46/23/1 N·m/s.
    thresholds:
      Fx: [700, 460, 230, 10]
      Fy: [700, 460, 230, 10]
      Fz: [700, 460, 230, 10]
      Mx: [70, 46, 23, 1]
      My: [70, 46, 23, 1]
      Mz: [70, 46, 23, 1]
