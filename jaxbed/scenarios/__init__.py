"""Scenarios: families of scenes with their own keys, plugged into the generic scene layer.

`derksen` (Derksen 2015, settling of heavy cylinders in granular beds) is registered here; its
built-in scene files sit beside this module. `analytic` holds the closed-form flows the validation
scenes compare with. A new scenario is a `scene.Scenario` given to `scene.register_scenario`
(docs/design.md §3, "Scenarios as plug-ins").
"""

from ..scene import register_scenario
from .derksen import SCENARIO as DERKSEN

register_scenario(DERKSEN)

__all__ = ["DERKSEN"]
