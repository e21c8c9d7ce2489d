"""Grids of runs (DESIGN §7): planned once, trained one after another, several at once or on Ray."""
