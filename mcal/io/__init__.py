"""File input and output, kept out of the physics, engine and analysis layers."""
