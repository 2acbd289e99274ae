"""Fog density from images (``docs/estimate.md``).

* :func:`estimate_fog` -- with depth: extinction, MOR, airlight and a 95 % interval by a robust
  fit of :math:`I = J t + A (1 - t)`, :math:`t = e^{-\\beta d}` (with or without the clear image);
* :func:`fade_density` -- without depth: a no-reference fog density in the spirit of FADE
  (Choi, You & Bovik 2015) with Gaussians fitted on fogsim's own streets;
* :func:`estimate_mor_cnn` -- without depth: MOR and an interval from a small CNN trained on
  fogsim's own fog (needs torch; ``docs/estimate_cnn.md``);
* :func:`estimate_fog_directional` -- with the clear image, depth and the camera: forward-
  scattering sunlit fog (directional airlight and dimming, the wide-angle extinction of extended
  surfaces; ``docs/estimate.md#path-traced-fog``);
* :func:`fit_medium` / :func:`defog` -- fog and scene apart: the medium and airlight fitted
  across views with depth and poses, the clear scene in closed form (``docs/defog.md``; module
  :mod:`fogsim.estimate.disentangle`: ``fogsim.estimate.defog`` is the function);
* :func:`estimate_folder` -- a folder of images: a CSV/JSON report and a plot against the truth.
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no SciPy, OpenCV or Matplotlib until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["batch", "cnn", "density", "directional", "disentangle", "fade", "ranking",
                "validation"],
    submod_attrs={
        "batch": ["REPORT_COLUMNS", "estimate_folder", "read_truth", "write_report", "plot_mor"],
        "cnn": ["CnnEstimate", "estimate_mor_cnn", "load_regressor"],
        "disentangle": ["DefogResult", "MediumFit", "View", "defog", "fit_medium", "refog"],
        "directional": ["DirectionalFogEstimate", "estimate_fog_directional", "surface_extent_rad"],
        "density": ["FogEstimate", "distance_bins", "estimate_fog", "global_fit",
                    "pixel_transmittance"],
        "fade": ["FEATURE_NAMES", "FadeModel", "FadeResult", "default_models",
                 "fade_density", "fade_features", "fade_score"],
        "ranking": ["agreement", "agreement_report", "read_judgements", "write_ranking_page"],
    },
)

__all__ = [
    "agreement", "agreement_report", "read_judgements", "write_ranking_page",
    "FEATURE_NAMES",
    "REPORT_COLUMNS",
    "CnnEstimate", "estimate_mor_cnn", "load_regressor",
    "DefogResult", "MediumFit", "View", "defog", "fit_medium", "refog",
    "DirectionalFogEstimate", "estimate_fog_directional", "surface_extent_rad",
    "FadeModel",
    "FadeResult",
    "FogEstimate",
    "default_models",
    "distance_bins",
    "estimate_fog",
    "estimate_folder",
    "fade_density",
    "fade_features",
    "fade_score",
    "global_fit",
    "pixel_transmittance",
    "plot_mor",
    "read_truth",
    "write_report",
]
