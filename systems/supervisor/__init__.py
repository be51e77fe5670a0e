"""The safety supervisor: ISO/TS 15066 speed and separation monitoring and
power and force limiting over closerange's sensing."""
