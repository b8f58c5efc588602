"""Reading and writing: trial folders, rosbag2 bags, labels files, every command's inputs
(``loading`` above ``sources`` above ``bags`` above ``playback``), the original tool's text
format, the JSON form of an encoding, and synthetic trials. May import ``taxonomy`` only.
"""
