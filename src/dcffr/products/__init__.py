"""Frequency-response products as data, their required response and delivery scoring.

``load_product("gb-dc-lf")`` or ``load_product("my_product.toml")``; see ``docs/products.md``.
"""

from .response import (activation_onsets_s, curve_array, fraction_from_curve, prequalification_profile,
                       profile_frequency_hz, required_energy_mwh, required_fraction,
                       required_power_mw)
from .schema import (DEFAULT_TOLERANCE, Product, list_products, load_product, load_product_file,
                     product_from_dict)
from .scoring import Requirement, score_delivery

__all__ = ["DEFAULT_TOLERANCE", "Product", "Requirement", "activation_onsets_s", "curve_array",
           "fraction_from_curve", "list_products", "load_product", "load_product_file",
           "prequalification_profile", "product_from_dict", "profile_frequency_hz",
           "required_energy_mwh", "required_fraction", "required_power_mw", "score_delivery"]
