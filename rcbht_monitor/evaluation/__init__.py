"""How well the models do: the thesis protocol, repeated CV, the anytime protocol, and the
report text. May import everything below ``online`` (``learn``, ``features``, ``viz``).
"""
