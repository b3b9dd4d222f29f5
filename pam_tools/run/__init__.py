"""pam-run and what it starts: the run plan, the node graph or the loop process, supervision, the verdict."""
