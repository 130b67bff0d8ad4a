"""Robot guidance: a simulated follower of the guide stream, and the paper's robotic test end to end."""
