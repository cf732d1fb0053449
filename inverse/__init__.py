"""relief inverse package."""
