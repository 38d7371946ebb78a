"""The LEO attitude and health task (paper Sec. IV.B): Basilisk and surrogate backends."""
