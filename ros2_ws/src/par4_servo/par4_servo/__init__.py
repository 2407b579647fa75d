"""Par4 leg-edge visual servo: N+ e and D_inv to joint-velocity commands."""
