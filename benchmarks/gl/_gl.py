"""Raw OpenGL entry points through ``eglGetProcAddress`` and ctypes.

moderngl covers programs, buffers, vertex arrays and textures, but has no
stencil API and no depth-stencil renderbuffer; those (and every piece of fixed
function state the passes set) go through the functions below, resolved once
per context. Mesa's EGL returns core functions from ``eglGetProcAddress``
(EGL_KHR_get_all_proc_addresses), so libGL.so is not needed.
"""
from __future__ import annotations

import ctypes
from ctypes import c_double, c_float, c_int, c_uint, c_ubyte, c_void_p

# Enumerants (glcorearb.h).
DEPTH_BUFFER_BIT = 0x0100
STENCIL_BUFFER_BIT = 0x0400
COLOR_BUFFER_BIT = 0x4000
NEVER, LESS, EQUAL, LEQUAL, GREATER, NOTEQUAL, GEQUAL, ALWAYS = range(0x0200, 0x0208)
KEEP, ZERO, REPLACE, INCR, DECR, INVERT = 0x1E00, 0, 0x1E01, 0x1E02, 0x1E03, 0x150A
INCR_WRAP, DECR_WRAP = 0x8507, 0x8508
FRONT, BACK, FRONT_AND_BACK = 0x0404, 0x0405, 0x0408
CCW = 0x0901
CULL_FACE = 0x0B44
DEPTH_TEST = 0x0B71
STENCIL_TEST = 0x0B90
BLEND = 0x0BE2
SCISSOR_TEST = 0x0C11
POLYGON_OFFSET_FILL = 0x8037
DEPTH_CLAMP = 0x864F
FRAMEBUFFER = 0x8D40
READ_FRAMEBUFFER, DRAW_FRAMEBUFFER = 0x8CA8, 0x8CA9
RENDERBUFFER = 0x8D41
FRAMEBUFFER_COMPLETE = 0x8CD5
COLOR_ATTACHMENT0 = 0x8CE0
DEPTH_ATTACHMENT = 0x8D00
DEPTH_STENCIL_ATTACHMENT = 0x821A
DEPTH24_STENCIL8 = 0x88F0
DEPTH_COMPONENT32F = 0x8CAC
RGBA32F, R32F = 0x8814, 0x822E
TEXTURE_2D = 0x0DE1
DEPTH_COMPONENT, STENCIL_INDEX, DEPTH_STENCIL = 0x1902, 0x1901, 0x84F9
RED, RGBA = 0x1903, 0x1908
FLOAT, UNSIGNED_BYTE = 0x1406, 0x1401
PACK_ALIGNMENT = 0x0D05
NEAREST = 0x2600
FUNC_ADD = 0x8006
ONE = 1
TEXTURE0 = 0x84C0
TEXTURE_MIN_FILTER, TEXTURE_MAG_FILTER = 0x2801, 0x2800
TEXTURE_WRAP_S, TEXTURE_WRAP_T = 0x2802, 0x2803
CLAMP_TO_EDGE = 0x812F
TEXTURE_COMPARE_MODE = 0x884C
NONE = 0
COLOR = 0x1800

_SIGNATURES = {
    # name: (restype, argtypes)
    "glEnable": (None, [c_uint]),
    "glDisable": (None, [c_uint]),
    "glStencilFunc": (None, [c_uint, c_int, c_uint]),
    "glStencilFuncSeparate": (None, [c_uint, c_uint, c_int, c_uint]),
    "glStencilOp": (None, [c_uint, c_uint, c_uint]),
    "glStencilOpSeparate": (None, [c_uint, c_uint, c_uint, c_uint]),
    "glStencilMask": (None, [c_uint]),
    "glColorMask": (None, [c_ubyte, c_ubyte, c_ubyte, c_ubyte]),
    "glDepthMask": (None, [c_ubyte]),
    "glDepthFunc": (None, [c_uint]),
    "glCullFace": (None, [c_uint]),
    "glFrontFace": (None, [c_uint]),
    "glPolygonOffset": (None, [c_float, c_float]),
    "glBlendFunc": (None, [c_uint, c_uint]),
    "glBlendEquation": (None, [c_uint]),
    "glClearColor": (None, [c_float, c_float, c_float, c_float]),
    "glClearDepth": (None, [c_double]),
    "glClearStencil": (None, [c_int]),
    "glClear": (None, [c_uint]),
    "glClearBufferfv": (None, [c_uint, c_int, c_void_p]),
    "glViewport": (None, [c_int, c_int, c_int, c_int]),
    "glFinish": (None, []),
    "glFlush": (None, []),
    "glGetError": (c_uint, []),
    "glPixelStorei": (None, [c_uint, c_int]),
    "glReadBuffer": (None, [c_uint]),
    "glDrawBuffers": (None, [c_int, c_void_p]),
    "glReadPixels": (None, [c_int, c_int, c_int, c_int, c_uint, c_uint, c_void_p]),
    "glGenFramebuffers": (None, [c_int, c_void_p]),
    "glDeleteFramebuffers": (None, [c_int, c_void_p]),
    "glBindFramebuffer": (None, [c_uint, c_uint]),
    "glCheckFramebufferStatus": (c_uint, [c_uint]),
    "glFramebufferRenderbuffer": (None, [c_uint, c_uint, c_uint, c_uint]),
    "glFramebufferTexture2D": (None, [c_uint, c_uint, c_uint, c_uint, c_int]),
    "glGenRenderbuffers": (None, [c_int, c_void_p]),
    "glDeleteRenderbuffers": (None, [c_int, c_void_p]),
    "glBindRenderbuffer": (None, [c_uint, c_uint]),
    "glRenderbufferStorage": (None, [c_uint, c_uint, c_int, c_int]),
    "glGenTextures": (None, [c_int, c_void_p]),
    "glBindTexture": (None, [c_uint, c_uint]),
    "glActiveTexture": (None, [c_uint]),
    "glTexImage2D": (None, [c_uint, c_int, c_int, c_int, c_int, c_int, c_uint, c_uint, c_void_p]),
    "glTexParameteri": (None, [c_uint, c_uint, c_int]),
    "glBlitFramebuffer": (None, [c_int] * 8 + [c_uint, c_uint]),
}


class GL:
    """The GL functions above as attributes without the ``gl`` prefix
    (``gl.StencilOpSeparate(...)``); needs a current context."""

    def __init__(self, libegl: str = "libEGL.so.1"):
        egl = ctypes.CDLL(libegl)
        egl.eglGetProcAddress.restype = c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        for name, (res, args) in _SIGNATURES.items():
            addr = egl.eglGetProcAddress(name.encode())
            if not addr:
                raise RuntimeError(f"benchmarks.gl: eglGetProcAddress found no {name}")
            setattr(self, name[2:], ctypes.CFUNCTYPE(res, *args)(addr))

    def check(self, where: str) -> None:
        """Raise on a pending GL error (after set-up, not in timed loops)."""
        err = self.GetError()
        if err:
            raise RuntimeError(f"benchmarks.gl: GL error 0x{err:04x} in {where}")
