"""Command-line tools: the glamr CLI, bag player, recorder, offline runner, bag maker,
benchmarks."""
