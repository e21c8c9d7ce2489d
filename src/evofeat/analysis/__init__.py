"""What an experiment folder shows: statistics (numpy/scipy on arrays), figures (matplotlib) and the
report that puts them together (`evofeat report`)."""
