"""One thin router per resource of the dashboard API."""
