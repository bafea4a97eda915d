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

Global exposure flicker scales ``alpha`` of every pixel alike, and ``CD`` with it:
both are divided by the median ``alpha`` over the frame first (the frame brought to the plate's
exposure). A pixel is then *foreground* when
``CD > cd`` or ``alpha < shadow_low`` or ``alpha > highlight_high``; otherwise it is a shadow
(``alpha < 1 - bg_band``) or highlight (``alpha > 1 + bg_band``) *candidate*, or background.
Two tests beyond Horprasert et al. then look at a candidate's neighbourhood (the window's pixels
that are not already foreground, so nothing bleeds in from the person): its RMS ``CD`` above
``cd_local`` (a dark body part of nearly the background's hue: small but consistent ``CD``;
a real shadow: noise only), and optionally (``ncc > 0``) the correlation of its texture with
the plate's (a real shadow keeps the floor's texture). Candidates that pass both are *shadow*
or *highlight*, never foreground.

:class:`Classifier` first finds the region of interest: the bounding box of the 4x4 blocks whose
mean colour differs from the plate's by far more than their noise (plus a margin); the steps
above then run on that box only, a third of the frame or less for one person with a shadow.
Outside it, no pixel could be more than an isolated noise speck, which the clean-up drops anyway.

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
        Lower bound of the per-channel noise spread, 8-bit grey levels. The CLI raises it for
        lossy input (:data:`scapecap.background.subtract.LOSSY_SIGMA_FLOOR`).
    median : int
        Side of the median filter applied to the raw foreground (odd, pixels; 1 = none).
    open_px : int
        Radius of the morphological opening (removes specks), pixels; 0 = none.
    close_px : int
        Radius of the morphological closing (bridges gaps), pixels; 0 = none.
    max_hole : float
        Holes (background regions enclosed by foreground) smaller than this fraction of the
        silhouette's area are filled; larger ones (e.g. the gap between an arm and the body) stay.
    keep_fraction : float
        Connected components smaller than this fraction of the largest are dropped.
    min_area : int
        Components smaller than this many pixels are dropped.
    ncc : float
        Texture test for shadow and highlight candidates: where the plate is textured, a real
        shadow keeps the plate's texture, so a candidate whose local normalised cross-correlation
        with the plate is below ``ncc`` is foreground (a body part of the background's hue).
        0 disables the test.
    cd_local : float
        Shadow and highlight candidates whose chromaticity distortion, RMS over the window's
        non-foreground pixels (``ncc_window``), exceeds this are foreground: a dark body part
        of nearly the background's hue has a small but consistent ``CD``, a real shadow only
        noise (RMS about 1.4). 0 disables the test.
    adapt : bool
        When the frame's median ``CD^2`` exceeds that of pure noise (the noise spread was
        underestimated, as with JPEG frames), scale ``CD`` down to match; never up.
    halo_px : int
        For lossy input (JPEG frames, videos: chroma at half resolution, ringing): in a ring of
        this many pixels along the foreground's border, a pixel stays foreground only if its
        luma differs from the (exposure-corrected) plate by more than ``halo_luma``. 0 = off;
        the CLI picks 2 for JPEG frames and lossy videos, 0 for lossless frames and videos.
    halo_luma : float
        Grey levels; see ``halo_px``.
    halo_alpha : float
        The luma test of ``halo_px`` alone erodes skin and other parts of about the plate's
        luma by a pixel all round (fingertips, the top of the head). Of the ring's pixels it would
        drop, keep those that are at least this much foreground as a blend ``I = a F + (1 - a) E``
        of the plate's colour ``E`` and the person's colour ``F`` nearby (the mean over the
        ``_MATTE_WINDOW`` window of the foreground kept, one pixel in from its border), where
        ``|F - E|`` is at least ``_MATTE_CONTRAST`` grey levels. 0 = off. A walk of 800x600
        frames as JPEG q90 measured mask IoU 0.9841 against 0.9767 with the luma test alone;
        as mp4v video 0.9774 against 0.9706.
    gain : bool
        Divide ``alpha`` and ``CD`` by the median ``alpha`` over the image first (global
        exposure flicker), so that ``shadow_low``, ``highlight_high``, ``bg_band`` and ``cd`` are
        relative to the frame's exposure. A synthesized walk's frames at 0.8 x the plates'
        exposure measured IoU 0.985 / 0.974 / 0.971 / 0.985 (cameras 0-3) against 0.979 / 0.966 /
        0.819 / 0.959 with ``alpha`` alone divided (the dark trousers went among the shadows);
        at 1.0 x 0.984 / 0.972 / 0.969 / 0.984.
    ncc_window : int
        Side of the window of the ``cd_local`` and ``ncc`` tests, pixels (odd).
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
    ncc: float = 0.0
    gain: bool = True
    cd_local: float = 2.0
    adapt: bool = True
    halo_px: int = 0
    halo_luma: float = 20.0
    halo_alpha: float = 0.5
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
        if self.halo_px < 0:
            raise ValueError(f"halo_px must be >= 0; got {self.halo_px}")
        if not 0 <= self.halo_alpha <= 1:
            raise ValueError(f"halo_alpha must be in [0, 1]; got {self.halo_alpha}")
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
        if r.size > 40000:
            r = r[::2, ::2]  # a quarter of the responses is plenty for a median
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
_SUB = 4  # the global medians (gain, adapt) use every _SUB-th row and column
_BLOCK = 4  # block side of the region-of-interest test, pixels
_BLOCK_D2 = 49.0  # squared block distance (noise spreads) above which a block differs from the plate
_ROI_MARGIN = 2 * _BLOCK  # pixels around the differing blocks that are classified too


class Classifier:
    """:func:`classify` with everything that depends only on the model precomputed.

    Build once per camera, call per frame: ``fg, shadow, highlight = Classifier(model, t)(frame)``.
    Same results as :func:`distortions` plus the threshold rules and the texture test (see
    :class:`Thresholds`).

    ``roi=True`` (default) classifies only the region of interest found by a block-mean test
    (see ``_roi``); pixels outside it are background. Off when the texture test (``ncc > 0``)
    is on, or for images under 8x8 pixels.
    """

    def __init__(self, model: BackgroundModel, thresholds: Thresholds = Thresholds(), roi: bool = True):
        self.model = model
        self.t = thresholds.validated()
        w, inv_denom, inv_s = model.terms()
        self.w3, self.inv_s3 = np.ascontiguousarray(w), np.ascontiguousarray(inv_s)
        self._ones = np.ones((1, 3), np.float32)
        self.inv_denom = inv_denom
        self.denom = (1.0 / inv_denom).astype(np.float32)
        # the terms at the 1-in-16 subsample the global medians (gain, adapt) are taken from
        self._sub = tuple(np.ascontiguousarray(a[::_SUB, ::_SUB]) for a in (self.w3, self.inv_s3, self.inv_denom, self.denom))
        # region of interest (see _roi): block means of the plate and their noise spread
        h, w_ = model.image_hw
        hc, wc = h // _BLOCK, w_ // _BLOCK
        self.roi = bool(roi) and thresholds.ncc <= 0 and hc >= 2 and wc >= 2
        if self.roi:
            cut = (slice(0, hc * _BLOCK), slice(0, wc * _BLOCK))
            self.block_e = cv2.resize(model.mean[cut], (wc, hc), interpolation=cv2.INTER_AREA)
            # mean of B*B independent noises: variance mean(s^2) / B^2; plus the rounding of the
            # frame's block means to integers, twice (uniform: 1/12 + 1/4 * 1/12)
            var = cv2.resize(model.spread[cut] ** 2, (wc, hc), interpolation=cv2.INTER_AREA) / _BLOCK ** 2 + 5.0 / 48.0
            self.block_inv_s = (1.0 / np.sqrt(var)).astype(np.float32)
        k = self.t.ncc_window
        self.ksize = (k, k)
        self.y_e = (model.mean @ _GRAY).astype(np.float32)
        self.textured = None
        if self.t.ncc > 0:
            gray = (model.mean @ _GRAY).astype(np.float32)
            # window means with the window clipped at the image border (as in _ncc)
            def bsum(img):
                return cv2.boxFilter(img, -1, self.ksize, normalize=False, borderType=cv2.BORDER_CONSTANT)

            n = bsum(np.ones_like(gray))
            mu = bsum(gray) / n
            var = np.maximum(bsum(gray * gray) / n - mu * mu, 0)
            noise = (model.spread @ _GRAY) / np.sqrt(1.0 + 1.0 / model.n_plates)
            self.textured = np.sqrt(var) > self.t.texture * noise
            self.gray_e = gray
            self.mu_e = mu.astype(np.float32)
            self.sd_e = np.sqrt(var).astype(np.float32)

    def _check(self, frame):
        frame = np.asarray(frame)
        if frame.shape != self.model.mean.shape:
            raise ValueError(f"frame must be {self.model.mean.shape} like the background model; got {frame.shape}")
        return frame

    def _cd2(self, frame: np.ndarray, terms=None):
        """(alpha, CD^2, float frame) of a frame (or of a crop of it with the matching crop of
        the terms ``(w3, inv_s3, inv_denom, denom)``)."""
        w3, inv_s3, inv_denom, denom = terms if terms is not None else (self.w3, self.inv_s3, self.inv_denom, self.denom)
        f = np.asarray(frame, dtype=np.float32)
        # alpha = sum_c I_c (E_c / s_c^2) / sum_c (E_c / s_c)^2; cv2.transform sums the channels
        alpha = cv2.transform(cv2.multiply(f, w3), self._ones)
        alpha = cv2.multiply(alpha, inv_denom)
        # CD^2 = sum_c (I_c / s_c)^2 - alpha^2 sum_c (E_c / s_c)^2
        z = cv2.multiply(f, inv_s3)
        cd2 = cv2.transform(cv2.multiply(z, z), self._ones)
        cd2 -= cv2.multiply(cv2.multiply(alpha, alpha), denom)
        return alpha, cd2, f

    def _roi(self, frame, g: float):
        """Rows and columns ``(y0, y1, x0, x1)`` outside which no pixel can be foreground, shadow or
        highlight, or None when the frame is the background everywhere.

        A cheap test first: block means (``_BLOCK`` x ``_BLOCK``) of the frame against those of the
        exposure-corrected plate, in units of their noise spread (a block mean has a quarter of
        a pixel's noise): blocks with a squared distance above ``_BLOCK_D2`` (chi-square with 3
        degrees of freedom: false alarms about 1e-10 per block) differ from the background. The
        expensive classification then runs on their bounding box grown by ``_ROI_MARGIN`` pixels
        plus the windows' radii. What it misses outside is never a silhouette: isolated pixels
        and specks far below ``min_area``, which the clean-up drops anyway.
        """
        hc, wc = self.block_e.shape[:2]
        # 4x4 block means as two 2x2 halvings (OpenCV's fast path; each rounds to integers)
        half = cv2.resize(frame[:hc * _BLOCK, :wc * _BLOCK], (2 * wc, 2 * hc), interpolation=cv2.INTER_AREA)
        blocks = cv2.resize(half, (wc, hc), interpolation=cv2.INTER_AREA)
        d = cv2.multiply(cv2.subtract(blocks.astype(np.float32), g * self.block_e), self.block_inv_s)
        d2 = cv2.transform(cv2.multiply(d, d), self._ones)
        x, y, bw, bh = cv2.boundingRect(cv2.compare(d2, _BLOCK_D2, cv2.CMP_GT))
        if bw == 0:
            return None
        h, w = frame.shape[:2]
        m = _ROI_MARGIN + self.t.ncc_window // 2 + self.t.halo_px
        return (max(0, y * _BLOCK - m), min(h, (y + bh) * _BLOCK + m),
                max(0, x * _BLOCK - m), min(w, (x + bw) * _BLOCK + m))

    def distortions(self, frame: np.ndarray):
        """(alpha, cd), each (H, W) float32: see :func:`distortions`."""
        alpha, cd2, _ = self._cd2(self._check(frame))
        np.maximum(cd2, 0, out=cd2)
        return alpha, np.sqrt(cd2)

    def _local_mean(self, values, ys, xs, fg):
        """Mean of ``values`` ((H, W) float32) over the non-foreground pixels of the
        ``ncc_window`` window around each pixel ``(ys, xs)``, from integral images over the
        pixels' bounding box; 0 where fewer than a third of the window is left."""
        r = self.t.ncc_window // 2
        h, w = values.shape
        cy0, cy1 = max(0, int(ys.min()) - r), min(h, int(ys.max()) + r + 1)
        cx0, cx1 = max(0, int(xs.min()) - r), min(w, int(xs.max()) + r + 1)
        crop = (slice(cy0, cy1), slice(cx0, cx1))
        wgt = (~fg[crop]).astype(np.float32)
        y0, y1 = np.maximum(ys - r, 0) - cy0, np.minimum(ys + r + 1, h) - cy0
        x0, x1 = np.maximum(xs - r, 0) - cx0, np.minimum(xs + r + 1, w) - cx0

        def box(img):
            S = cv2.integral(img, sdepth=cv2.CV_64F)
            return S[y1, x1] - S[y0, x1] - S[y1, x0] + S[y0, x0]

        n = box(wgt)
        mean = box(np.maximum(values[crop], 0) * wgt) / np.maximum(n, 1.0)
        mean[n < (self.t.ncc_window ** 2) / 3.0] = 0.0
        return mean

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
        frame = self._check(frame)
        t = self.t
        g, k = 1.0, 1.0
        if t.gain or t.adapt:
            # the global medians below come from a 1-in-16 subsample of the pixels
            a_sub, cd2_sub, _ = self._cd2(frame[::_SUB, ::_SUB], self._sub)
        if t.gain:
            # global exposure change: the median brightness ratio (the person covers less than
            # half of the image)
            g = float(np.median(a_sub))
            if not 0.5 < g < 2.0:
                g = 1.0
        if t.adapt:
            # noise underestimated (e.g. JPEG frames: the plate's fine-grain noise is smoothed
            # away, the frame-to-plate differences are not): scale CD^2 so that its median over
            # the frame is that of pure noise, chi^2 with 2 dof: 2 ln 2
            # (CD^2 at the plate's exposure, as _classify compares it: divided by g^2)
            k = min(max(float(np.median(cd2_sub)) / (g * g) / (2.0 * np.log(2.0)), 1.0), 100.0)
        if not self.roi:
            return self._classify(frame, (0, frame.shape[0], 0, frame.shape[1]), g, k)
        box = self._roi(frame, g)
        h, w = frame.shape[:2]
        if box is not None and (box[1] - box[0]) * (box[3] - box[2]) > 0.6 * h * w:
            # most of the frame (e.g. JPEG frames, whose noise is underestimated): no gain
            return self._classify(frame, (0, h, 0, w), g, k)
        full = [np.zeros((h, w), bool) for _ in range(3)]
        if box is not None:
            y0, y1, x0, x1 = box
            for out, part in zip(full, self._classify(frame, box, g, k)):
                out[y0:y1, x0:x1] = part
        return tuple(full)

    def _classify(self, frame, box, g: float, k: float):
        """(foreground, shadow, highlight) of the pixels in ``box`` = (y0, y1, x0, x1), given the
        frame's exposure gain ``g`` and noise scale ``k`` (CD^2 is divided by it)."""
        t = self.t
        y0, y1, x0, x1 = box
        crop = (slice(y0, y1), slice(x0, x1))
        alpha, cd2, f = self._cd2(frame[crop], tuple(a[crop] for a in (self.w3, self.inv_s3, self.inv_denom, self.denom)))
        if g != 1.0:
            alpha *= 1.0 / g
            # the frame at the plate's exposure: its colour offsets from the plate's line scale
            # with the exposure too, so a darker frame must not hide a dark body part of nearly
            # the background's hue among the shadows (CD / g)
            cd2 *= 1.0 / (g * g)
        if k > 1.0:
            cd2 *= 1.0 / k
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
        if t.cd_local > 0:
            ys, xs = np.nonzero(cand)
            if ys.size:
                lost = self._local_mean(cd2, ys, xs, fg) > t.cd_local * t.cd_local
                fg[ys[lost], xs[lost]] = True
                cand[ys[lost], xs[lost]] = False
        if t.halo_px > 0:
            # lossy input (JPEG, video): chroma is stored at half resolution and rings, so the
            # person's colour bleeds into the background next to it. In a ring of halo_px pixels
            # along the foreground's border, keep only pixels with a clear luma difference.
            y = cv2.transform(f, _GRAY[None, :])
            luma = np.abs(y - g * self.y_e[crop]) > t.halo_luma
            disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * t.halo_px + 1, 2 * t.halo_px + 1))
            inner = cv2.erode(fg.view(np.uint8), disk, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
            ring = fg & ~(inner | luma)  # what the luma test drops
            fg &= inner | luma
            if t.halo_alpha > 0 and ring.any():
                fg |= ring & (matte_alpha(f, g * self.model.mean[crop], fg) >= t.halo_alpha)
        shadow = cand & (alpha < 1.0)
        highlight = cand & (alpha > 1.0)
        return fg, shadow, highlight


#: Window (pixels, odd) over which :func:`matte_alpha` averages the person's colour.
_MATTE_WINDOW = 9
#: Least distance between the person's colour and the plate's (grey levels, RGB) for a blend
#: to be judged; nearer, :func:`matte_alpha` gives 0.
_MATTE_CONTRAST = 12.0


def matte_alpha(frame: np.ndarray, plate: np.ndarray, fg: np.ndarray) -> np.ndarray:
    """(H, W) float32: how much of each pixel is the person, as the blend ``I = a F + (1 - a) E``.

    ``frame`` (H, W, 3) float32 and ``plate`` (H, W, 3) the expected background colour, both
    grey levels; ``fg`` (H, W) bool the foreground. ``F`` is the mean frame colour over the
    foreground one pixel in from its border, in the ``_MATTE_WINDOW`` window around the pixel;
    ``a = (I - E) . (F - E) / |F - E|^2``. 0 where the window holds no such pixel or ``|F - E|``
    is under ``_MATTE_CONTRAST``."""
    core = cv2.erode(fg.view(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)),
                     borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(np.float32)
    win = (_MATTE_WINDOW, _MATTE_WINDOW)
    n = cv2.boxFilter(core, -1, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
    person = cv2.boxFilter(frame * core[..., None], -1, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
    d = person / np.maximum(n, 1e-6)[..., None] - plate
    n2 = np.sum(d * d, axis=2)
    a = np.sum((frame - plate) * d, axis=2) / np.maximum(n2, 1e-6)
    a[(n < 0.5) | (n2 < _MATTE_CONTRAST ** 2)] = 0.0
    return a.astype(np.float32)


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
