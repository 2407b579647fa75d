"""Par4 leg-edge detection and tracking from camera images."""
