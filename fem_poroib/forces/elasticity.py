"""The network's elasticity by model name: an energy material or the lattice springs."""

from ..errors import ParameterError
from .energy import HyperelasticForce
from .materials import MATERIALS, get_material
from .springs import SpringForce

__all__ = ["ELASTICITY_MODELS", "elastic_force"]

ELASTICITY_MODELS = ("neo-hookean", "linear", "spring")


def elastic_force(model, network, mu_E, lambda_E):
    """The network's elastic force for a model name: an energy material (``neo-hookean``, ``linear``)
    or the lattice-spring network (``spring``, which requires λ_E = μ_E)."""
    if model == "spring":
        return SpringForce(network, lambda_E, mu_E)
    if model not in MATERIALS:
        raise ParameterError("model", f"must be one of {', '.join(ELASTICITY_MODELS)}", model)
    return HyperelasticForce(network, get_material(model, mu_E=mu_E, lambda_E=lambda_E))

