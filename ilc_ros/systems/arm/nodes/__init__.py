"""The arm system's nodes."""
