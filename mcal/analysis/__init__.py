"""Analysis on top of the engine: acceptance against tolerances, summaries, inference."""
