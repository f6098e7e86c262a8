"""The application around the models: the fit/localize/evaluate steps (``pipeline``), run
folders (``workflow``, ``run_folder``) and the labelled fingerprinting references
(``fingerprinting``).

The fingerprinting classes load scikit-learn, so they are imported on first use: the command line
reads and checks its input before paying for that.
"""

__all__ = ["KNNFingerprinting", "GPRegressionFingerprinting"]


def __getattr__(name):
    if name in __all__:
        from . import fingerprinting

        return getattr(fingerprinting, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
