"""The run directory (docs/design.md#the-run-directory): its files, written atomically, its lock,
its records, and reading run folders back."""
