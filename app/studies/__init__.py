"""Studies of the method: the speed benchmark, the quality comparison against ARAP, scenarios."""
