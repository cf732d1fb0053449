"""relief's rasterizer: Mitsuba scenes drawn by vectorized Dr.Jit array code.

    import mitsuba_plugins, raster
    mitsuba_plugins.register()
    frame = raster.render(mi.load_file("scene.xml"), spp=4)
    rgb = np.asarray(frame.color)

See :func:`raster.render.render` and :class:`raster.render.Frame`.
"""
from .render import Frame, render  # noqa: F401
from .scene import SceneData, load  # noqa: F401
from .shading import Phong, XToon  # noqa: F401
