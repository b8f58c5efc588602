"""The ROS-free cores of the online nodes: segmenter, composer and monitor.

Messages between them are plain dicts (sent as JSON in ``std_msgs/String``, schemas in
docs/messages.md and :mod:`.messages`); the nodes only convert ROS messages to calls of these
classes. May import ``taxonomy`` and ``features``; only :mod:`.monitor` imports ``learn`` (the
bundle, scored with numpy). No scikit-learn, no ROS.
"""
