"""relief raster package."""
