"""Par4 simulator: joint states, synthetic camera images, ground truth."""
