"""Learned fog (optional extra ``torch``): fog translation of clear images without depth.

* :mod:`fogsim.learn.translator` -- a small U-Net that maps a clear sRGB image and a requested
  density (MOR) to the parameters of the scattering model: a per-pixel ray distance, a global
  airlight and a small bounded residual, composed as :math:`I = tR + (1-t)L + r` in linear
  light (so its inverse is analytic, :func:`~fogsim.learn.translator.defog_with`); and the
  unstructured baseline of the same size that predicts the foggy image directly.

Nothing here imports torch at module load; the networks need it (``pip install 'fogsim[learn]'``)
and say so with a :class:`~fogsim.errors.FogsimDependencyError` when it is missing.
``docs/learned_fog.md`` has the training recipe and the held-out evidence.
"""

import lazy_loader as _lazy

__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["translator"],
    submod_attrs={
        "translator": [
            "TranslationOutputs", "Translation", "build_translator", "compose_translation",
            "defog_with", "load_translator", "save_translator", "translate",
        ],
    },
)

__all__ = ["Translation", "TranslationOutputs", "build_translator", "compose_translation",
           "defog_with", "load_translator", "save_translator", "translate"]
