"""Per-pixel background model and colour classification with shadow suppression.

The model follows Horprasert, Harwood and Davis (1999), "A statistical approach for real-time
robust background subtraction and shadow detection". Every pixel ``i`` has an expected colour
``E_i`` (the mean of the clean plates) and a per-channel spread ``s_i``. An observed colour ``I_i``
is split into

* the brightness distortion ``alpha_i = argmin_a sum_c ((I_ic - a E_ic) / s_ic)^2``
  ``= sum_c I_ic E_ic / s_ic^2  /  sum_c (E_ic / s_ic)^2``: how much brighter or darker the pixel
  is along its expected colour (1 = as the plate, 0.5 = half as bright, as under a cast shadow);
* the chromaticity distortion ``CD_i = sqrt(sum_c ((I_ic - alpha_i E_ic) / s_ic)^2)``: how far the
  colour is from that line, in units of the noise spread (so ``CD`` is already normalised: pure
  sensor noise gives ``CD`` of about 1.4, the mean of a chi distribution with 2 degrees of
  freedom). Horprasert et al. divide by the per-pixel RMS of ``CD`` over many training frames;
  with one or a few plates we use the noise spread itself, which is the same normalisation when
  the noise is Gaussian.

A pixel is *foreground* when ``CD > cd`` or ``alpha < shadow_low`` or ``alpha > highlight_high``;
otherwise it is *shadow* (``alpha < 1 - bg_band``), *highlight* (``alpha > 1 + bg_band``) or
*background*. Global exposure flicker scales ``alpha`` of every pixel alike and leaves ``CD``
nearly unchanged, so it is absorbed in the same way.

The spread ``s`` comes from the plates when there are several (per-pixel variance, smoothed over
a small window so that a few plates give a stable estimate) and otherwise from a robust
estimate of the sensor noise of the single plate (:func:`estimate_noise_sigma`), or from a
configured ``sigma``. Either way it is bounded below by ``sigma_floor`` (quantisation and
unmodelled noise) and includes the plate's own noise: the difference of a frame and the mean of
``N`` plates has variance ``sigma^2 (1 + 1/N)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Thresholds:
    """Decision thresholds of the Horprasert classifier and of the mask clean-up.

    Attributes
    ----------
    cd : float
        Chromaticity distortion above which a pixel is foreground, in noise standard deviations.
    shadow_low : float
        Lowest brightness distortion ``alpha`` still accepted as a cast shadow; darker is foreground.
    highlight_high : float
        Highest ``alpha`` still accepted as a highlight or exposure change; brighter is foreground.
    bg_band : float
        ``|alpha - 1| <= bg_band`` is plain background (only for the shadow/highlight labels).
    sigma_floor : float
        Lower bound of the per-channel noise spread, 8-bit grey levels.
    median : int
        Side of the median filter applied to the raw foreground (odd, pixels; 1 = none).
    open_px : int
        Radius of the morphological opening (removes specks), pixels; 0 = none.
    close_px : int
        Radius of the morphological closing (bridges gaps), pixels; 0 = none.
    max_hole : float
        Holes (background regions enclosed by foreground) smaller than this fraction of their
        component's area are filled; larger ones (e.g. the gap between an arm and the body) stay.
    keep_fraction : float
        Connected components smaller than this fraction of the largest are dropped.
    min_area : int
        Components smaller than this many pixels are dropped.
    ncc : float
        Texture test for shadow and highlight candidates: where the plate is textured, a real
        shadow keeps the plate's texture, so a candidate whose local normalised cross-correlation
        with the plate is below ``ncc`` is foreground (a body part of the background's hue).
        0 disables the test.
    gain : bool
        Divide ``alpha`` by its median over the image first (global exposure flicker), so that
        ``shadow_low``, ``highlight_high`` and ``bg_band`` are relative to the frame's exposure.
    ncc_window : int
        Side of the correlation window, pixels (odd).
    texture : float
        The plate counts as textured where its local standard deviation (grey) exceeds
        ``texture`` times the noise spread.
    """

    cd: float = 3.0
    shadow_low: float = 0.45
    highlight_high: float = 1.3
    bg_band: float = 0.08
    sigma_floor: float = 1.5
    median: int = 1
    open_px: int = 0
    close_px: int = 0
    max_hole: float = 0.01
    keep_fraction: float = 0.05
    min_area: int = 50
    ncc: float = 0.5
    gain: bool = True
    ncc_window: int = 5
    texture: float = 2.5

    def as_dict(self) -> dict:
        return asdict(self)

    def validated(self) -> "Thresholds":
        """Return self after checking ranges; ValueError naming the bad field otherwise."""
        if not self.cd > 0:
            raise ValueError(f"cd must be > 0; got {self.cd}")
        if not 0 <= self.shadow_low < 1:
            raise ValueError(f"shadow_low must be in [0, 1); got {self.shadow_low}")
        if not self.highlight_high > 1:
            raise ValueError(f"highlight_high must be > 1; got {self.highlight_high}")
        if self.median < 1 or self.median % 2 == 0:
            raise ValueError(f"median must be an odd integer >= 1; got {self.median}")
        if self.open_px < 0 or self.close_px < 0:
            raise ValueError(f"open_px and close_px must be >= 0; got {self.open_px}, {self.close_px}")
        if not 0 <= self.keep_fraction <= 1:
            raise ValueError(f"keep_fraction must be in [0, 1]; got {self.keep_fraction}")
        if self.ncc_window < 3 or self.ncc_window % 2 == 0:
            raise ValueError(f"ncc_window must be an odd integer >= 3; got {self.ncc_window}")
        if not 0 <= self.max_hole <= 1:
            raise ValueError(f"max_hole must be in [0, 1]; got {self.max_hole}")
        return self


@dataclass(frozen=True)
class BackgroundModel:
    """Per-pixel background statistics of one camera, precomputed for :func:`classify`.

    Attributes
    ----------
    mean : (H, W, 3) float32
        Expected colour ``E``, BGR, 8-bit grey levels.
    spread : (H, W, 3) float32
        Noise spread ``s`` of ``frame - E`` per channel, grey levels (> 0).
    n_plates : int
        Number of clean plates the model was built from.
    """

    mean: np.ndarray
    spread: np.ndarray
    n_plates: int

    @property
    def image_hw(self) -> tuple[int, int]:
        return self.mean.shape[:2]

    def terms(self):
        """Precomputed ``(E / s^2, 1 / sum_c (E/s)^2, 1 / s)``, each float32."""
        inv_s = 1.0 / self.spread
        w = self.mean * inv_s * inv_s
        denom = np.sum((self.mean * inv_s) ** 2, axis=2)
        inv_denom = 1.0 / np.maximum(denom, 1e-6)
        return w.astype(np.float32), inv_denom.astype(np.float32), inv_s.astype(np.float32)


def estimate_noise_sigma(image: np.ndarray) -> np.ndarray:
    """Robust per-channel estimate of additive sensor noise in one image.

    The image is filtered with Immerkaer's (1996) Laplacian-difference kernel
    ``[[1,-2,1],[-2,4,-2],[1,-2,1]]``, which removes planar intensity and leaves white noise
    scaled by 6 (the kernel's L2 norm); the median absolute response over all pixels (robust to
    texture and edges, which touch only a minority of pixels) divided by ``0.6745 * 6`` estimates
    the noise standard deviation.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8 or float

    Returns
    -------
    sigma : (3,) or (1,) float64, grey levels
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[0] < 3 or img.shape[1] < 3:
        raise ValueError(f"image must be (H, W[, C]) with H, W >= 3; got {np.shape(image)}")
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    out = []
    for c in range(img.shape[2]):
        r = cv2.filter2D(img[..., c], cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
        out.append(float(np.median(np.abs(r))) / (0.6745 * 6.0))
    return np.array(out)


def fit_background_model(plates, sigma: float | None = None, sigma_floor: float = 1.5) -> BackgroundModel:
    """Build the per-pixel background model from one or more clean plates.

    Parameters
    ----------
    plates : sequence of (H, W, 3) uint8
        Clean plates of one camera (BGR), all the same size.
    sigma : float, optional
        Sensor noise standard deviation in grey levels. Default: the per-pixel variance of the
        plates when there are at least 3, else :func:`estimate_noise_sigma` of the plates.
    sigma_floor : float
        Lower bound of the spread, grey levels.

    Returns
    -------
    BackgroundModel
    """
    plates = [np.asarray(p) for p in plates]
    if not plates:
        raise ValueError("plates must hold at least one (H, W, 3) image; got none")
    shape = plates[0].shape
    for p in plates:
        if p.ndim != 3 or p.shape[2] != 3 or p.shape != shape:
            raise ValueError(f"plates must all be (H, W, 3) of one size; got {p.shape} and {shape}")
    n = len(plates)
    stack = np.stack(plates).astype(np.float32)
    mean = stack.mean(axis=0)
    if n >= 2:
        # plates taken under exposure flicker: scale each to the common exposure first (the
        # median brightness ratio to the mean), so the variance is the noise, not the flicker
        ref = np.maximum(mean.sum(axis=2), 1.0)
        gains = np.array([np.median(p.sum(axis=2)[::2, ::2] / ref[::2, ::2]) for p in stack], np.float32)
        stack /= np.clip(gains, 0.5, 2.0)[:, None, None, None]
        mean = stack.mean(axis=0)
    if sigma is not None:
        var = np.full(shape, float(sigma) ** 2, np.float32)
    elif n >= 3:
        var = stack.var(axis=0, ddof=1)
        # a few samples give a noisy variance: pool it over a 7x7 window
        var = cv2.blur(var, (7, 7), borderType=cv2.BORDER_REFLECT)
    else:
        sig = np.median(np.stack([estimate_noise_sigma(p) for p in plates]), axis=0)
        var = np.broadcast_to((sig ** 2).astype(np.float32), shape).copy()
    var = var * (1.0 + 1.0 / n)
    spread = np.sqrt(np.maximum(var, float(sigma_floor) ** 2)).astype(np.float32)
    return BackgroundModel(mean.astype(np.float32), spread, n)


def distortions(model: BackgroundModel, frame: np.ndarray, terms=None):
    """Brightness and chromaticity distortion of every pixel of a frame.

    Parameters
    ----------
    model : BackgroundModel
    frame : (H, W, 3) uint8, BGR, same size as the model
    terms : optional precomputed ``model.terms()``

    Returns
    -------
    alpha : (H, W) float32
        Brightness distortion (1 = as the background).
    cd : (H, W) float32
        Chromaticity distortion, noise standard deviations.
    """
    frame = np.asarray(frame)
    if frame.shape != model.mean.shape:
        raise ValueError(f"frame must be {model.mean.shape} like the background model; got {frame.shape}")
    w, inv_denom, inv_s = terms if terms is not None else model.terms()
    f = frame.astype(np.float32)
    # alpha = sum_c I_c E_c / s_c^2 / sum_c (E_c / s_c)^2
    alpha = np.einsum("hwc,hwc->hw", f, w) * inv_denom
    # CD^2 = sum_c (I_c / s_c)^2 - alpha^2 sum_c (E_c / s_c)^2   (expanding the square)
    z = f * inv_s
    cd2 = np.einsum("hwc,hwc->hw", z, z) - alpha * alpha / inv_denom
    cd = np.sqrt(np.maximum(cd2, 0.0))
    return alpha, cd


_GRAY = np.array([0.114, 0.587, 0.299], np.float32)  # BGR -> luma weights


class Classifier:
    """:func:`classify` with everything that depends only on the model precomputed.

    Build once per camera, call per frame: ``fg, shadow, highlight = Classifier(model, t)(frame)``.
    Same results as :func:`distortions` plus the threshold rules and the texture test (see
    :class:`Thresholds`).
    """

    def __init__(self, model: BackgroundModel, thresholds: Thresholds = Thresholds()):
        self.model = model
        self.t = thresholds.validated()
        w, inv_denom, inv_s = model.terms()
        self.w3, self.inv_s3 = np.ascontiguousarray(w), np.ascontiguousarray(inv_s)
        self._ones = np.ones((1, 3), np.float32)
        self.inv_denom = inv_denom
        self.denom = (1.0 / inv_denom).astype(np.float32)
        k = self.t.ncc_window
        self.ksize = (k, k)
        gray = (model.mean @ _GRAY).astype(np.float32)
        # window means with the window clipped at the image border (as in _ncc)
        ones = np.ones_like(gray)
        n = cv2.boxFilter(ones, -1, self.ksize, normalize=False, borderType=cv2.BORDER_CONSTANT)
        mu = cv2.boxFilter(gray, -1, self.ksize, normalize=False, borderType=cv2.BORDER_CONSTANT) / n
        var = np.maximum(cv2.boxFilter(gray * gray, -1, self.ksize, normalize=False, borderType=cv2.BORDER_CONSTANT) / n - mu * mu, 0)
        noise = (model.spread @ _GRAY) / np.sqrt(1.0 + 1.0 / model.n_plates)
        self.textured = (np.sqrt(var) > self.t.texture * noise) if self.t.ncc > 0 else None
        self.gray_e = gray.astype(np.float32)
        self.mu_e = mu.astype(np.float32)
        self.sd_e = np.sqrt(var).astype(np.float32)

    def _cd2(self, frame: np.ndarray):
        frame = np.asarray(frame)
        if frame.shape != self.model.mean.shape:
            raise ValueError(f"frame must be {self.model.mean.shape} like the background model; got {frame.shape}")
        f = frame.astype(np.float32)
        # alpha = sum_c I_c (E_c / s_c^2) / sum_c (E_c / s_c)^2; cv2.transform sums the channels
        alpha = cv2.transform(f * self.w3, self._ones)
        alpha *= self.inv_denom
        # CD^2 = sum_c (I_c / s_c)^2 - alpha^2 sum_c (E_c / s_c)^2
        z = f * self.inv_s3
        np.multiply(z, z, out=z)
        cd2 = cv2.transform(z, self._ones)
        cd2 -= alpha * alpha * self.denom
        return alpha, cd2, f

    def distortions(self, frame: np.ndarray):
        """(alpha, cd), each (H, W) float32: see :func:`distortions`."""
        alpha, cd2, _ = self._cd2(frame)
        np.maximum(cd2, 0, out=cd2)
        return alpha, np.sqrt(cd2)

    def _ncc(self, f, ys, xs, fg=None):
        """Normalised cross-correlation of the frame's and the plate's grey levels in the window
        around each pixel ``(ys, xs)``: ``(mean(I E) - mean(I) mean(E)) / (sd_I sd_E)``, from
        integral images over the bounding box of the listed pixels (windows clipped at the
        image border). With ``fg`` ((H, W) bool), the means run over the window's pixels that
        are not foreground, so that a shadow next to the person is judged on the shadow alone;
        a pixel with fewer than a third of its window left gets NaN."""
        r = self.t.ncc_window // 2
        h, w = f.shape[:2]
        cy0, cy1 = max(0, int(ys.min()) - r), min(h, int(ys.max()) + r + 1)
        cx0, cx1 = max(0, int(xs.min()) - r), min(w, int(xs.max()) + r + 1)
        crop = (slice(cy0, cy1), slice(cx0, cx1))
        gray = cv2.transform(f[crop], _GRAY[None, :])
        e = self.gray_e[crop]
        y0, y1 = np.maximum(ys - r, 0) - cy0, np.minimum(ys + r + 1, h) - cy0
        x0, x1 = np.maximum(xs - r, 0) - cx0, np.minimum(xs + r + 1, w) - cx0

        def box(img):
            S = cv2.integral(img, sdepth=cv2.CV_64F)
            return S[y1, x1] - S[y0, x1] - S[y1, x0] + S[y0, x0]

        if fg is None:
            n = ((y1 - y0) * (x1 - x0)).astype(np.float64)
            mu_e, var_e = self.mu_e[ys, xs], self.sd_e[ys, xs].astype(np.float64) ** 2
        else:
            wgt = (~fg[crop]).astype(np.float32)
            gray = gray * wgt
            ew = e * wgt
            n = box(wgt)
            n_ok = n >= (self.t.ncc_window ** 2) / 3.0
            n = np.maximum(n, 1.0)
            mu_e = box(ew) / n
            var_e = np.maximum(box(ew * e) / n - mu_e * mu_e, 0)
        mu_i = box(gray) / n
        var_i = np.maximum(box(gray * gray) / n - mu_i * mu_i, 1e-6)  # gray * gray = w I^2 as w is 0/1
        cov = box(gray * e) / n - mu_i * mu_e
        ncc = cov / (np.sqrt(var_i) * np.maximum(np.sqrt(var_e), 1e-3))
        if fg is not None:
            ncc[~n_ok] = np.nan
        return ncc

    def __call__(self, frame: np.ndarray):
        alpha, cd2, f = self._cd2(frame)
        t = self.t
        if t.gain:
            # global exposure change: the median brightness ratio (the person covers less than
            # half of the image), from a 1-in-16 subsample
            g = float(np.median(alpha[::4, ::4]))
            if 0.5 < g < 2.0:
                alpha *= 1.0 / g
        fg = cd2 > t.cd * t.cd
        fg |= alpha < t.shadow_low
        fg |= alpha > t.highlight_high
        cand = ~fg & (np.abs(alpha - 1.0) > t.bg_band)
        if self.textured is not None:
            test = cand & self.textured
            ys, xs = np.nonzero(test)
            if ys.size:
                lost = self._ncc(f, ys, xs, fg) < t.ncc  # NaN (too little context): kept
                fg[ys[lost], xs[lost]] = True
                cand[ys[lost], xs[lost]] = False
        shadow = cand & (alpha < 1.0)
        highlight = cand & (alpha > 1.0)
        return fg, shadow, highlight


def classify(model: BackgroundModel, frame: np.ndarray, thresholds: Thresholds = Thresholds()):
    """Label every pixel foreground / shadow / highlight (one-off; use :class:`Classifier` per camera).

    Returns
    -------
    foreground : (H, W) bool
    shadow : (H, W) bool
        Darker than the background along its colour: ``alpha`` in ``[shadow_low, 1 - bg_band)``,
        small ``CD``, and the plate's texture kept.
    highlight : (H, W) bool
        Brighter along its colour, within ``(1 + bg_band, highlight_high]``.
    """
    return Classifier(model, thresholds)(frame)
