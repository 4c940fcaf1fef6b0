"""The managers the states consult: progress, blockades, 4-way precedence, moving traffic, lane changes."""
