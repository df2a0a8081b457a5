"""Full-pipeline reference (issue 4): GM-ODE sampler (CONVENTIONS §7) driven by given initial noise, pairwise
scale calibration and N-hop RANSAC Kabsch (CONVENTIONS §8, paper Algorithm 1) fed given hypothesis draws.

Sampler arithmetic is f32 (as the network); calibration and RANSAC are f64.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from . import model as M

EPS = 1e-6


# ----------------------------------------------------------------------------- sampler (CONVENTIONS §7)
def parse_gm(raw: torch.Tensor, logstd: torch.Tensor, k: int, c: int):
    """raw [T, K*C + K] -> means [T, K, C] (index k*C + c), logw [T, K] (log-softmax), logstd [T, 1]."""
    t = raw.shape[0]
    means = raw[:, : k * c].reshape(t, k, c)
    logw = torch.log_softmax(raw[:, k * c: k * c + k], dim=-1)
    return means, logw, logstd


def u_to_x0(means_u, logw, logstd_u, x_t, sigma: float):
    """mu_x0 = x_t - sigma mu_u; logstd_x0 = logstd_u + ln max(sigma, 1e-6)."""
    return x_t[:, None, :] - sigma * means_u, logw, logstd_u + math.log(max(sigma, EPS))


def gm_mean(means, logw):
    return (torch.softmax(logw, dim=-1)[..., None] * means).sum(dim=1)


def posterior_mean(means, logw, logstd, x, x_b, sigma: float, sigma_b: float):
    """CONVENTIONS §7 post_mean: E[x0 | x] from the x0-GM predicted at (x_b, sigma_b)."""
    s = max(sigma, EPS)
    sb = max(sigma_b, EPS)
    a, ab = 1 - s, 1 - sb
    zeta = (a / s) ** 2 - (ab / sb) ** 2
    nu = (a / s) * x / s - (ab / sb) * x_b / sb  # [T, C]
    v = torch.exp(2 * logstd)  # [T, 1]
    d = torch.clamp(v * zeta + 1, min=EPS)  # [T, 1]
    mu2 = (v[:, :, None] * nu[:, None, :] + means) / d[:, :, None]
    l = logw + (means * (nu[:, None, :] - 0.5 * zeta * means)).sum(dim=-1) / d
    return (torch.softmax(l, dim=-1)[..., None] * mu2).sum(dim=1)


@torch.no_grad()
def gm_ode_sample(model: M.UniPose9D, pair_feat: torch.Tensor, x_init: torch.Tensor, steps: int = 16,
                  substeps: int = 2):
    """-> (x at sigma = 0 [T, C], trajectory [steps + 1, T, C]: x before each network step and the final x)."""
    cfg = model.cfg
    k, c = cfg["gm_components"], cfg["nocs_channels"]
    n = steps * substeps
    sig = [1.0 - j / n for j in range(n)] + [0.0]
    x = x_init.clone().float()
    traj = [x.clone()]
    tcount = x.shape[0]
    for i in range(steps):
        sb = sig[i * substeps]
        xb = x.clone()
        t = torch.full((tcount,), 1000.0 * sb, dtype=torch.float32)
        o = M.run_nocs_head(model, pair_feat, xb, t)
        mu_u, logw, ls_u = parse_gm(o["nocs.raw"], o["nocs.logstd"], k, c)
        mu, logw, ls = u_to_x0(mu_u, logw, ls_u, xb, sb)
        for s in range(substeps):
            j = i * substeps + s
            if s == 0:
                x0 = gm_mean(mu, logw)
            else:
                x0 = posterior_mean(mu, logw, ls, x, xb, sig[j], sb)
            x = x + (x - x0) / sig[j] * (sig[j + 1] - sig[j])
        traj.append(x.clone())
    return x, torch.stack(traj)


def gm_to_iso_gaussian(means, logw, logstd):
    """mean [T, C]; var [T, 1] = sum_k w_k mean_c (mu_kc - mean_c)^2 + exp(2 logstd)."""
    w = torch.softmax(logw, dim=-1)
    mean = (w[..., None] * means).sum(dim=1)
    var = (w * ((means - mean[:, None, :]) ** 2).mean(dim=-1)).sum(dim=1, keepdim=True) + torch.exp(2 * logstd)
    return mean, var


def gm_mul_iso_gaussian(means, logw, logstd, g_mean, g_var):
    gm_var = torch.exp(2 * logstd)
    nf = torch.clamp(g_var + gm_var, min=EPS)  # [T, 1]
    m2 = (g_var[:, :, None] * means + gm_var[:, :, None] * g_mean[:, None, :]) / nf[:, :, None]
    logits = logw - 0.5 / nf * ((means - g_mean[:, None, :]) ** 2).sum(dim=-1)
    ls = logstd + 0.5 * torch.log(g_var) - 0.5 * torch.log(nf)
    return m2, torch.log_softmax(logits, dim=-1), ls


@torch.no_grad()
def gm_ode_sample_order2(model: M.UniPose9D, pair_feat: torch.Tensor, x_init: torch.Tensor, steps: int = 16,
                         substeps: int = 2, ca: float = 0.005):
    """GMFlow's second-order GM correction (docs/SAMPLER.md S5, no guidance),
    batched over pairs; GM arithmetic and x in f64, the network sees f32(x). -> (x [T, C] f32, traj)."""
    cfg = model.cfg
    k, c = cfg["gm_components"], cfg["nocs_channels"]
    n = steps * substeps
    sig = [1.0 - j / n for j in range(n)] + [0.0]
    times = [1000.0 * s for s in sig[:n]]
    x = x_init.double().clone()
    traj = [x.float().clone()]
    tcount = x.shape[0]
    prev = None  # (means, logw, logstd, x, t, h)
    for i in range(steps):
        t_raw = times[i * substeps]
        sb = t_raw / 1000.0
        h = t_raw - times[(i + 1) * substeps] if i < steps - 1 else t_raw
        xb = x.clone()
        o = M.run_nocs_head(model, pair_feat, xb.float(), torch.full((tcount,), t_raw, dtype=torch.float32))
        mu_u, logw, ls_u = parse_gm(o["nocs.raw"].double(), o["nocs.logstd"].double(), k, c)
        mu, logw, ls = u_to_x0(mu_u, logw, ls_u, xb, sb)
        mean, var = gm_to_iso_gaussian(mu, logw, ls)
        cur = (mu, logw, ls)
        if prev is not None:
            pmu, plogw, pls, px, pt, ph = prev
            mean_prev = posterior_mean(pmu, plogw, pls, xb, px, t_raw / 1000.0, pt / 1000.0)
            kk = 0.5 * h / ph
            ph_norm = ph / 1000.0
            err_power = var * ca
            fac = torch.sqrt(torch.clamp(1 - err_power / (ph_norm * ph_norm), min=0.0)) * kk
            bias = (mean - mean_prev) * fac
            bias_power = (bias * bias).mean(dim=-1, keepdim=True)
            bias = bias * torch.sqrt(torch.clamp(var / torch.clamp(bias_power, min=1e-6), max=1.0))
            new_mean = mean + bias
            new_var = var * torch.clamp(1 - bias_power / torch.clamp(var, min=1e-6), min=1e-6)
            nf = torch.clamp(var - new_var, min=EPS)
            r_var = var * new_var / nf
            r_mean = (var * new_mean - new_var * mean) / nf
            mu, logw, ls = gm_mul_iso_gaussian(mu, logw, ls, r_mean, r_var)
        prev = (cur[0], cur[1], cur[2], xb, t_raw, h)
        for s in range(substeps):
            j = i * substeps + s
            if s == 0:
                x0 = gm_mean(mu, logw)
            else:
                x0 = posterior_mean(mu, logw, ls, x, xb, sig[j], sb)
            x = x + (x - x0) / sig[j] * (sig[j + 1] - sig[j])
        traj.append(x.float().clone())
    return x.float(), torch.stack(traj)


# ----------------------------------------------------------------------------- pose (CONVENTIONS §8)
def kabsch(src: np.ndarray, dst: np.ndarray):
    """R, t minimizing sum |R src + t - dst|^2 (no scale), SVD with det fix; f64."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    if d == 0:
        d = 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cd - r @ cs


def kabsch_batch(src: np.ndarray, dst: np.ndarray):
    """Batched kabsch: src, dst [B, n, 3] -> R [B, 3, 3], t [B, 3]."""
    cs, cd = src.mean(axis=1, keepdims=True), dst.mean(axis=1, keepdims=True)
    h = np.einsum("bni,bnj->bij", src - cs, dst - cd)
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, 1, 2)))
    d[d == 0] = 1.0
    dm = np.zeros((len(d), 3, 3))
    dm[:, 0, 0] = 1.0
    dm[:, 1, 1] = 1.0
    dm[:, 2, 2] = d
    r = v @ dm @ np.swapaxes(u, 1, 2)
    return r, cd[:, 0] - np.einsum("bij,bj->bi", r, cs[:, 0])


def calibrate(points: np.ndarray, pairs: np.ndarray, nocs: np.ndarray):
    """Per pair gamma_T = |p_i2 - p_i1| / |x_i2 - x_i1|; pairs with |dx| < 1e-3 or non-finite dropped.
    -> keep [T] bool, gamma [T] (0 where dropped), obj [M, 2, 3] (gamma x), cam [M, 2, 3]."""
    x1, x2 = nocs[:, :3].astype(np.float64), nocs[:, 3:].astype(np.float64)
    p1, p2 = points[pairs[:, 0]].astype(np.float64), points[pairs[:, 1]].astype(np.float64)
    dx = np.linalg.norm(x2 - x1, axis=1)
    dp = np.linalg.norm(p2 - p1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        gamma = dp / dx
    keep = np.isfinite(nocs).all(axis=1) & (dx >= 1e-3) & np.isfinite(gamma)
    gamma = np.where(keep, gamma, 0.0)
    g = gamma[keep][:, None]
    obj = np.stack([g * x1[keep], g * x2[keep]], axis=1)
    cam = np.stack([p1[keep], p2[keep]], axis=1)
    return keep, gamma, obj, cam


def pair_residuals(r, t, obj, cam):
    """[M, 2] residuals |R x + t - p| of both correspondences of each kept pair."""
    return np.linalg.norm(obj @ r.T + t - cam, axis=2)


def ransac_nhop(obj, cam, sizes_inf, hyp, hops: int = 3, tau_factor0: float = 0.1, tau_factor: float = 0.05,
                min_inlier_ratio: float = 0.1, grow: float = 1.5):
    """N-hop RANSAC-Umeyama (CONVENTIONS §8). obj/cam [M, 2, 3] f64, sizes_inf [M] = |s_T|_inf of the kept pairs,
    hyp [hops, H, 2] indices into the kept pairs (distinct per row).
    Hop h: score every hypothesis with tau_h (pair inlier iff both residuals < tau), best = max score,
    ties to the lower index; then tau <- 0.05 mean_{inliers} |s|_inf if the best has >= 10% inlier pairs,
    else 1.5 tau. The largest inlier set over the hops is kept (a later hop replaces it only when
    strictly larger; a hop with no inlier never counts). tau_0 = 0.1 * the lower median of |s|_inf
    (element (M - 1) // 2 of the sorted values, as torch.median and the engine's geometry::nhop).
    -> (best inlier mask [M] or None when no hop found an inlier, index of the hop it came from, log)."""
    m = obj.shape[0]
    tau = tau_factor0 * float(np.sort(sizes_inf)[(m - 1) // 2])
    best_set, best_hop, hop_log = None, None, []
    for h in range(hops):
        a, b = hyp[h, :, 0], hyp[h, :, 1]
        src = np.concatenate([obj[a], obj[b]], axis=1)  # [H, 4, 3]
        dst = np.concatenate([cam[a], cam[b]], axis=1)
        rs, ts = kabsch_batch(src, dst)
        res = np.linalg.norm(np.einsum("hij,mcj->hmci", rs, obj) + ts[:, None, None, :] - cam[None], axis=3)
        inl_all = (res < tau).all(axis=2)  # [H, M]
        scores = inl_all.sum(axis=1)
        jb = int(np.argmax(scores))  # first maximum: ties go to the lower index
        inl, r, t = inl_all[jb].copy(), rs[jb], ts[jb]
        hop_log.append({"tau": tau, "best": jb, "score": int(scores[jb]), "R": r, "t": t, "inliers": inl,
                        "near_threshold": int((np.abs(res[jb] - tau) < 1e-3 * tau).sum()),
                        "second_score": int(np.sort(scores)[-2]) if len(scores) > 1 else -1})
        if inl.sum() > (0 if best_set is None else best_set.sum()):
            best_set, best_hop = inl.copy(), h
        if inl.sum() >= min_inlier_ratio * m and inl.sum() > 0:
            tau = tau_factor * float(sizes_inf[inl].mean())
        else:
            tau = grow * tau
    return best_set, best_hop, hop_log


def recover_pose(points, pairs, nocs, sizes, hyp, **kw):
    """CONVENTIONS §8 end to end -> dict of stage arrays."""
    keep, gamma, obj, cam = calibrate(points, pairs, nocs)
    s_kept = sizes[keep].astype(np.float64)
    s_inf = np.abs(s_kept).max(axis=1)
    best_set, best_hop, hops = ransac_nhop(obj, cam, s_inf, hyp, **kw)
    if best_set is None:  # no hop found an inlier: Kabsch over all kept pairs (the engine flags it weak)
        mask = np.ones(obj.shape[0], dtype=bool)
        r, t = kabsch(obj.reshape(-1, 3), cam.reshape(-1, 3))
        best_set = np.zeros(obj.shape[0], dtype=bool)
    elif best_set.sum() == 1:  # one pair cannot fix the rotation: that hop's minimal-sample hypothesis
        mask = best_set
        r, t = hops[best_hop]["R"], hops[best_hop]["t"]
    else:
        mask = best_set
        r, t = kabsch(obj[mask].reshape(-1, 3), cam[mask].reshape(-1, 3))
    size = s_kept[mask].mean(axis=0)
    return {
        "calib.keep": keep, "calib.gamma": gamma, "calib.obj": obj, "calib.cam": cam,
        "ransac.tau": np.array([h["tau"] for h in hops]),
        "ransac.best": np.array([h["best"] for h in hops], dtype=np.int64),
        "ransac.score": np.array([h["score"] for h in hops], dtype=np.int64),
        "ransac.R": np.stack([h["R"] for h in hops]), "ransac.t": np.stack([h["t"] for h in hops]),
        "ransac.inliers": best_set, "pose.R": r, "pose.t": t, "pose.size": size,
        "pose.inlier_ratio": np.array([best_set.sum() / max(len(best_set), 1)]),
        "_hops": hops,
    }


def draw_hypotheses(m: int, hops: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """[hops, H, 2] distinct index pairs into the M kept pairs."""
    a = rng.integers(0, m, size=(hops, h))
    b = (a + rng.integers(1, m, size=(hops, h))) % m
    return np.stack([a, b], axis=-1).astype(np.int64)


def rotation_angle_deg(r1, r2) -> float:
    """Angle of r1^T r2, as 2 asin(|r1 - r2|_F / sqrt(8)) (accurate for small angles, unlike acos)."""
    f = float(np.linalg.norm(np.asarray(r1, dtype=np.float64) - np.asarray(r2, dtype=np.float64)))
    return math.degrees(2 * math.asin(min(1.0, f / math.sqrt(8.0))))
