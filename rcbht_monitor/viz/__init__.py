"""Every matplotlib figure. May import ``taxonomy``, ``features`` and ``learn``.
"""
