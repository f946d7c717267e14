"""Pure physics: rotations, positions and schemes, the coefficient model, least squares.

Only numpy is used here; nothing in this package reads files or knows about configs.
"""
