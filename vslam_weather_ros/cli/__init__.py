"""Core command-line tools (no rclpy): generate, export, evaluate, sweep."""
