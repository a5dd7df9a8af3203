"""Build the generated C (and the closed-loop C) into cached shared libraries and load them."""
