"""Reference trajectory files shipped with swmrctl."""
