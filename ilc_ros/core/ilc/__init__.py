"""Learning-law building blocks shared by every system: filters, stability checks."""
