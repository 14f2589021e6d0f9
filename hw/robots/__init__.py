"""Robot description files shipped with swmrctl."""
