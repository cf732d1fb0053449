"""Is the bump fit's stall the optimiser or the loss?  Gauss-Newton with exact
Jacobians on the same generated scenes, and the loss on the segment from the
fitted map to the true one.

``python -m benchmarks.diagnose_fit_bump [--kind height] [--seed 14] [--spp 256]
[--iterations 12] [--diffuse]`` (not part of ``make bench``: minutes per scene).

The scene is ``scenes.bump_fit.generated(seed, kind)`` at the test's size (48²
images, 16² map), targets by Mitsuba at 1024 spp, held-out view at 256 spp
(as ``tests/inverse/test_fit_bump.py``).  Levenberg-Marquardt (Marquardt 1963:
(JᵀJ + λ diag JᵀJ) δ = -Jᵀr) on the texels from the flat map, every
iteration's renders at one seed (a deterministic least-squares problem).  The
Jacobian d image / d texels comes from Mitsuba's forward-mode derivative
(``integrator.render_forward``) by graph colouring (Curtis, Powell & Reid
1974): texels ``STRIDE`` apart in both directions are perturbed together, and a
pixel's derivative is credited to the texel of that colour nearest to where
its centre ray hits the plane (``inverse.bump_search.PixelFootprints``, a Mitsuba ray cast); a bilinear lookup
reaches two texels either way, so STRIDE = 5 keeps the colours apart for pixels
up to about two texels wide.  ``STRIDE²`` forward renders per channel and view
instead of one per texel.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

STRIDE = 5
RES, HRES, TARGET_SPP, EVAL_SPP = 48, 16, 1024, 256


def _case(kind, seed, diffuse=False):
    from scenes import bump_fit as bf

    def lobe_off(d):
        d["plane"]["bsdf"]["bsdf"]["specular_reflectance"] = 0.0   # roughplastic's lobe off
    _, start, truth, targets = bf.generated_case(seed, kind, res=RES, height_res=HRES, target_spp=TARGET_SPP,
                                                 edit=lobe_off if diffuse else None)
    return start, truth.astype(np.float64), targets, bf.param_of(kind)


def _texel_under_pixel_centres(scene, sensor, param, params):
    """Flat index (row v, column u) of the texel each pixel centre's primary ray
    hits on the plane (the bump search's footprints), -1 elsewhere."""
    from inverse.bump_search import PixelFootprints
    hits = PixelFootprints(scene, sensor, param, params)
    u, v = (np.array(c) for c in hits.si.uv)
    tu = np.clip(np.floor(u * HRES), 0, HRES - 1).astype(int)
    tv = np.clip(np.floor(v * HRES), 0, HRES - 1).astype(int)
    return np.where(np.array(hits.hit), tv * HRES + tu, -1)


class Problem:
    """Residuals and Jacobian of the training views as functions of the
    fitted channels ``x`` of the texture."""

    def __init__(self, scene, param, targets, kind, spp):
        import mitsuba as mi
        self.scene, self.param, self.spp = scene, param, spp
        self.params = mi.traverse(scene)
        self.views = list(range(len(scene.sensors()) - 1))
        self.targets = targets
        self.base = np.array(self.params[param], np.float64)
        self.chans = [0] if kind == "height" else [0, 1] if kind == "tilt" else [0, 1, 2]
        self.owner = [_texel_under_pixel_centres(scene, scene.sensors()[k], param, self.params)
                      for k in self.views]

    def texture(self, x):
        h = self.base.copy()
        h[..., self.chans] = np.asarray(x).reshape(HRES, HRES, len(self.chans))
        return h

    def _set(self, x, grad_mask=None):
        import drjit as dr
        import mitsuba as mi
        ht = mi.TensorXf(self.texture(x).astype(np.float32))
        if grad_mask is not None:
            dr.enable_grad(ht)
        self.params[self.param] = ht
        self.params.update()
        if grad_mask is not None:
            # push the tangent into the bitmap before render_forward's isolated scope
            dr.set_grad(ht, mi.TensorXf(grad_mask.astype(np.float32)))
            dr.enqueue(dr.ADMode.Forward, ht)
            dr.traverse(dr.ADMode.Forward, dr.ADFlag.ClearEdges)

    def residuals(self, x, seed):
        self._set(x)
        integ = self.scene.integrator()
        return np.concatenate([
            (np.array(integ.render(self.scene, self.scene.sensors()[k], seed=seed + k, spp=self.spp))
             - self.targets[k]).ravel() for k in self.views])

    def jacobian(self, x, seed):
        import scipy.sparse as sp
        integ = self.scene.integrator()
        nc = len(self.chans)
        rows, cols, vals = [], [], []
        offset = 0
        for k in self.views:
            owner = self.owner[k]
            ov, ou = np.divmod(np.maximum(owner, 0), HRES)
            for a in range(STRIDE):
                for b in range(STRIDE):
                    # the texel of colour (a, b) nearest each pixel's own texel
                    ri = ov + (a - ov) % STRIDE
                    ri = np.where(ri - ov > STRIDE // 2, ri - STRIDE, ri)
                    ci = ou + (b - ou) % STRIDE
                    ci = np.where(ci - ou > STRIDE // 2, ci - STRIDE, ci)
                    ok = (owner >= 0) & (ri >= 0) & (ri < HRES) & (ci >= 0) & (ci < HRES)
                    pix = np.nonzero(ok)[0]
                    for j, c in enumerate(self.chans):
                        mask = np.zeros(self.base.shape)
                        mask[a::STRIDE, b::STRIDE, c] = 1.0
                        self._set(x, mask)
                        tan = np.array(integ.render_forward(self.scene, self.params, self.scene.sensors()[k],
                                                            seed=seed + k, spp=self.spp)).reshape(-1, 3)
                        col = (ri[pix] * HRES + ci[pix]) * nc + j
                        for ch in range(3):
                            rows.append(offset + pix * 3 + ch)
                            cols.append(col)
                            vals.append(tan[pix, ch])
            offset += RES * RES * 3
        self._set(x)
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(offset, HRES * HRES * nc))


def levenberg_marquardt(problem, x, iterations, on_step):
    """Marquardt's damped Gauss-Newton steps, one seed per iteration."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl
    lam = 1e-2
    for it in range(iterations):
        seed = 10 * it
        r = problem.residuals(x, seed)
        J = problem.jacobian(x, seed)
        A, g = (J.T @ J).tocsc(), J.T @ r
        d = A.diagonal() + 1e-9
        f = float(r @ r)
        for _ in range(10):
            step = -spl.spsolve(A + lam * sp.diags(d), g)
            r2 = problem.residuals(x + step, seed)
            if float(r2 @ r2) < f:
                x, f, lam = x + step, float(r2 @ r2), max(lam / 3.0, 1e-6)
                break
            lam *= 4.0
        on_step(it, f / len(r), x)      # the loss of the iterate kept
    return x


def main(argv):
    p = argparse.ArgumentParser(prog="python -m benchmarks.diagnose_fit_bump")
    p.add_argument("--kind", default="height", choices=("height", "tilt", "normal"))
    p.add_argument("--seed", type=int, default=14)
    p.add_argument("--spp", type=int, default=256, help="samples per pixel of the fit's renders")
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("--diffuse", action="store_true", help="the roughplastic's specular lobe off (targets and fit)")
    args = p.parse_args(argv)
    import mitsuba_plugins
    mitsuba_plugins.register()
    import mitsuba as mi
    import inverse
    from inverse.fit_bump import psnr
    inverse.register()
    scene, truth, targets, param = _case(args.kind, args.seed, args.diffuse)
    problem = Problem(scene, param, targets, args.kind, args.spp)
    n = len(scene.sensors())

    def held_out(x):
        problem._set(x)
        return psnr(np.array(mi.render(scene, sensor=n - 1, spp=EVAL_SPP, seed=77)), targets[-1])

    x_true = truth[..., problem.chans].ravel()
    x0 = problem.base[..., problem.chans].ravel()
    r_true = problem.residuals(x_true, 0)
    print(f"{args.kind} {args.seed}: true map held-out {held_out(x_true):.2f} dB, training loss "
          f"{r_true @ r_true / len(r_true):.3e}; flat {held_out(x0):.2f} dB", flush=True)
    t0 = time.perf_counter()
    x = levenberg_marquardt(problem, x0, args.iterations, lambda it, loss, x: print(
        f"LM {it:3d}: training loss {loss:.3e}, held-out {held_out(x):.2f} dB, "
        f"{time.perf_counter() - t0:.0f} s", flush=True))
    print("segment from the fit to the true map (training loss at seed 0, held-out dB):")
    for t in np.linspace(0.0, 1.0, 11):
        xt = x + t * (x_true - x)
        r = problem.residuals(xt, 0)
        print(f"  t {t:.1f}: {r @ r / len(r):.3e}  {held_out(xt):.2f}", flush=True)
    print(f"correlation of the fitted and true channels: {np.corrcoef(x, x_true)[0, 1]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
