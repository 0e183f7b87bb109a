"""evaluator: a trained run's forward policy on a robot (sim or ROS 2), no learning; Table 3's
figures (`srrl eval`)."""
