"""Models: the per-checkpoint classifier, the failure-pattern model, the anytime prefix model and
its alarm policy, the bundle that ships them, and training.

``scoring``, ``policy`` and ``bundle`` need numpy alone (they are what the monitor loads);
``classifier``, ``pattern_model``, ``prefix_model`` and ``training`` fit with scikit-learn.
May import ``features``, ``taxonomy`` and the trial readers; not ``online`` or ``nodes``.
"""
