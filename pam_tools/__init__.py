"""Tools around the graph: the recorder, bag I/O, metrics, the in-process loop and `pam-run`."""
