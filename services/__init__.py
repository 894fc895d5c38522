"""empc: explicit model predictive control for power-electronic drives."""
