"""What a model reads: checkpoint encodings, label-count features, prefix (anytime) features,
failure-pattern features, and the labels trials carry.

numpy only. May import ``taxonomy`` and the trial readers; nothing above (``learn``,
``online``, ``nodes``).
"""
