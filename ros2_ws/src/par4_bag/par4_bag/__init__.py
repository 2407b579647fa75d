"""Par4 MCAP recording, replay, bag info, reports and offline re-processing."""
