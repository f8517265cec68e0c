"""project: see the README (not yet implemented; issue tracker has the plan)."""
