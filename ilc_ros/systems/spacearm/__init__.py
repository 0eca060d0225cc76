"""Free-floating space manipulator with reaction wheels."""
