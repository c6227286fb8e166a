"""Scene builders: the reference problems, used by the demos and the tests."""
