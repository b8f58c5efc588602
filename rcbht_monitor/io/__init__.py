"""Reading and writing: the original tool's text format, the JSON form of an encoding, and
synthetic trials. May import ``taxonomy`` only.
"""
