"""pam-live: the live view of a running graph (Foxglove WebSocket) and its layouts."""
