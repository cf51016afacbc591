"""Studies of flown swarms (scripts; see docs/flown-gap.md)."""
