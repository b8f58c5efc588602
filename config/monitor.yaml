# Parameters of the rcbht_monitor nodes (ros2 run ... --ros-args --params-file config/monitor.yaml).
# Generated from the nodes' declarations (rcbht_monitor/nodes/*.py PARAMS) by `make params`
# (python -m rcbht_monitor.nodes.params_file config/monitor.yaml): edit those, not this file.
# Every parameter has its default here; topic names are relative, so namespaces and remapping work;
# the keys match the node name in any namespace (/**/<node>). [run time: ...] says how a change on a
# running node (ros2 param set) is applied; [read-only] ones are refused (restart the node).

/**/wrench_player:
  ros__parameters:
    trial: ""                   # trial folder(s) or rosbag2 bag(s) to replay; several separated by
                                # ':' [read-only]
    task: ""                    # task file: topic names, state names, end state ("" = the shipped
                                # hiro_snap) [read-only]
    rate: 1.0                   # real-time factor (1.0 = as recorded; 5.0 = 1 kHz for the 200 Hz
                                # data) [run time: from the next trial]
    loop: false                 # start again after the last trial, for ever [run time: applied at
                                # the end of the list]
    repeat: 1                   # play the list of trials this many times (without loop) [run time:
                                # applied at the end of the list]
    start_delay: 1.0            # s to wait before the first sample, after the subscribers matched
                                # [read-only]
    trial_gap: 0.5              # s between two trials [run time: from the next trial]
    publish_clock: false        # publish /clock with the recorded time (for use_sim_time nodes)
                                # [read-only]
    frame_id: "ft_sensor"       # header.frame_id of the published wrench messages [run time: from
                                # the next trial]
    exit_when_done: true        # stop the process after the last trial (ignored with loop) [run
                                # time: applied at once]
    wait_for_subscribers: 5.0   # s to wait for a subscriber on wrench, controller_state,
                                # rcbht/trial [read-only]
    executor: "events"          # events (rclpy's C++ events executor) | single (single-threaded);
                                # it publishes from a thread of its own [read-only] (one of: events,
                                # single)

/**/trial_recorder:
  ros__parameters:
    output: ""                  # folder of the bags (one per trial) and LABELS.csv; created;
                                # required [read-only]
    task: ""                    # task file: topics, states, end_states, idle_timeout ("" = the
                                # shipped hiro_snap) [read-only]
    wrench_qos: "sensor_data"   # wrench subscription: sensor_data (best effort) | reliable
                                # [read-only] (one of: sensor_data, reliable)
    wrench_depth: 5000          # wrench subscription queue depth (samples buffered between two
                                # polls) [read-only]
    reorder_window: 0.2         # s each message is held so both topics are recorded in publication
                                # order [read-only]
    prefix: "trial-"            # bag names: <prefix><YYYYmmdd-HHMMSS-mmm>, the trial's start (local
                                # time) [read-only]
    labels: true                # take live labels from rcbht/label (success | failure[:class],
                                # [@trial]: a named trial) [read-only]
    tick_period: 0.01           # s between polls of the inputs (each records what the window
                                # released) [run time: applied at once]

/**/primitive_segmenter:
  ros__parameters:
    task: ""                    # task file (states, sample period, thresholds, topics; "" = the
                                # shipped hiro_snap) [read-only]
    profile: ""                 # threshold profile of the task ("" = its default_profile;
                                # hiro_snap: online) [read-only]
    wrench_qos: "sensor_data"   # wrench subscription: sensor_data (best effort) | reliable
                                # [read-only] (one of: sensor_data, reliable)
    wrench_depth: 5000          # wrench subscription queue depth (samples buffered while busy)
                                # [read-only]
    reorder_samples: 4          # samples held back so a late state message still lands exactly (4
                                # ms at 1 kHz; each is encoded on the way of a state verdict)
                                # [read-only]
    wrench_timeout: 1.0         # s (wall) without a wrench sample that end the running trial [run
                                # time: applied at the next tick (also to the running trial)]
    end_hold: 0.05              # s without a later sample before an announcement (e.g. end) is
                                # applied; a sample published before an end that comes later still
                                # is dropped (logged) [read-only]
    eval_period: 0.1            # s of message time between anytime evaluations (rcbht/prefix); 0 =
                                # none; must be the anytime model's [read-only]
    startup_hold: 4.0           # s after start that samples wait (unencoded) for the latched state
                                # history (Fast DDS sends it to a late joiner after a heartbeat: up
                                # to 3 s) [read-only]
    executor: "events"          # events: a timer polls the inputs (node <name>_input) | single:
                                # callbacks [read-only] (one of: events, single)
    poll_period: 0.005          # s between polls of the inputs (events; a state wakes one at once)
                                # [run time: applied at once]
    await_sample: 0.01          # s a poll waits for the first sample after a state message (applies
                                # it at once; events executor) [run time: applied at once]
    nice: 0                     # added to the niceness of the node's process (< 0 needs privileges)
                                # [read-only]
    realtime_priority: 0        # 1-99: SCHED_FIFO at this priority where allowed (CAP_SYS_NICE /
                                # rtprio limit); 0: normal scheduling [read-only]

/**/behavior_composer:
  ros__parameters:
    task: ""                    # task file ("" = the shipped hiro_snap); must be the segmenter's
                                # [read-only]
    profile: ""                 # threshold profile ("" = the task's default); must be the
                                # segmenter's [read-only]
    publish_period: 0.2         # s between updates of one axis on rcbht/composites and
                                # rcbht/behaviors (0: none); computed only while someone subscribes,
                                # and then it delays state summaries (one axis's rebuild per tick):
                                # set 0 here and 0.2 on the anytime_composer [run time: applied at
                                # once]
    state_summaries: true       # answer checkpoints with rcbht/state_summary [read-only]
    anytime_features: false     # answer prefix messages with rcbht/prefix (the anytime_composer's
                                # job) [read-only]
    executor: "events"          # events (rclpy's events executor: less CPU and latency) | single
                                # (single-threaded) [read-only] (one of: events, single)
    nice: 0                     # added to the niceness of the node's process (< 0 needs privileges)
                                # [read-only]
    realtime_priority: 0        # 1-99: SCHED_FIFO at this priority where allowed (CAP_SYS_NICE /
                                # rtprio limit); 0: normal scheduling [read-only]

/**/anytime_composer:
  ros__parameters:
    task: ""                    # task file ("" = the shipped hiro_snap); must be the segmenter's
                                # [read-only]
    profile: ""                 # threshold profile ("" = the task's default); must be the
                                # segmenter's [read-only]
    publish_period: 0.0         # > 0: publish rcbht/composites, rcbht/behaviors from each prefix
                                # encoding (every axis, at most this often; no extra cost; open
                                # segments included) [run time: applied at once]
    state_summaries: false      # the behavior_composer answers checkpoints [read-only]
    anytime_features: true      # answer prefix messages with rcbht/prefix (features for
                                # rcbht/p_failure) [read-only]
    executor: "events"          # events (rclpy's events executor: less CPU and latency) | single
                                # (single-threaded) [read-only] (one of: events, single)
    nice: 10                    # lower CPU priority: on a busy machine the state verdicts go first
                                # [read-only]
    realtime_priority: 0        # 1-99: SCHED_FIFO at this priority where allowed (CAP_SYS_NICE /
                                # rtprio limit); 0: normal scheduling [read-only]

/**/failure_monitor:
  ros__parameters:
    model: ""                   # model bundle path; "" = the bundle shipped with the package [run
                                # time: loaded and checked at once (refused with the reason if it
                                # does not load or is of another task or profile); the running trial
                                # finishes on the old bundle, the next trial uses the new one]
    task: ""                    # task file the bundle must have been trained for ("" = no check; a
                                # summary of another task than the bundle's gets no verdict anyway)
                                # [read-only]
    executor: "events"          # events (rclpy's events executor: less CPU and latency) | single
                                # (single-threaded) [read-only] (one of: events, single)
    nice: 0                     # added to the niceness of the node's process (< 0 needs privileges)
                                # [read-only]
    realtime_priority: 0        # 1-99: SCHED_FIFO at this priority where allowed (CAP_SYS_NICE /
                                # rtprio limit); 0: normal scheduling [read-only]
