"""relief: command line and image files. The renderers live in
``mitsuba_plugins``, ``raster`` and ``inverse``; scenes in ``scenes``."""
