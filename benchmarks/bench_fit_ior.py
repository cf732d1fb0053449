"""inverse.fit_ior: renders and seconds until |eta - true| < 1e-3, LM and BFGS against the mi.ad.Adam baseline."""
from __future__ import annotations

import numpy as np

RES, FIT_SPP, TARGET_SPP = 64, 128, 2048
TRUE_ETA, INIT, TOL = 1.52, 1.3, 1e-3


def _fits():
    import mitsuba as mi
    import inverse
    import scenes
    from scenes.glass import ETA_KEY
    inverse.register()
    # the target: Mitsuba's own dielectric and path tracer, another seed, many samples
    ref = mi.load_dict(scenes.build("glass", res=RES, spp=TARGET_SPP, eta=TRUE_ETA, builtin=True))
    target = np.array(mi.render(ref, seed=7))
    out = {}
    for method in ("lm", "bfgs", "adam"):
        scene = mi.load_dict(scenes.build("glass", res=RES, spp=FIT_SPP, eta=INIT), optimize=False)
        # warm-up: compiles the render kernels (JAX recompiles the step per fit; that stays in)
        inverse.fit_ior(scene, target, ETA_KEY, init=INIT, method=method, max_steps=1)
        r = inverse.fit_ior(scene, target, ETA_KEY, init=INIT, method=method,
                            max_steps=100 if method == "adam" else 30)
        out[method] = r
    return out


def _reach(r):
    hit = r.first_within(TRUE_ETA, TOL)
    if hit is None:
        return None, r.renders, r.seconds
    return hit, hit["renders"], hit["seconds"]


def run():
    fits = _fits()
    rows = []
    hit_a, renders_a, sec_a = _reach(fits["adam"])
    for method in ("lm", "bfgs"):
        hit, renders, sec = _reach(fits[method])
        r = fits[method]
        label = (f"{method} to |d eta|<{TOL:g}: {renders if hit else 'not reached, ' + str(renders)} renders"
                 f" / adam {renders_a if hit_a else 'not reached, ' + str(renders_a)}"
                 f" (final {method} {r.value:.5f}, adam {fits['adam'].value:.5f}, true {TRUE_ETA})")
        rows.append((label, sec, sec_a))
    return rows


if __name__ == "__main__":
    import mitsuba_plugins
    mitsuba_plugins.register()
    for row in run():
        print(row)
