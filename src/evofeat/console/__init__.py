"""What evofeat prints: progress lines, the status table, cost estimates and replays."""
