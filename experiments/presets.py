"""The thesis' presets, for the experiment scripts' ``from presets import PRESETS``: they live in the package
(spgjax/presets.py), so that an installed spgjax's ``spgjax-run`` has them too."""

from spgjax.presets import PRESETS  # noqa: F401
