"""Data: the collection protocol (campaign), datasets from bags, training windows. No rclpy."""
