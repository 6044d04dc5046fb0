"""Geometric templates: each symbolic action of the domain as steps of motions and gripper commands."""

from services.planner.templates.actions import TEMPLATES, Template, template_for
from services.planner.templates.grounding import Grounding
from services.planner.templates.params import DEFAULT_TEMPLATES, TemplateParams, load_template_params

__all__ = [
    "DEFAULT_TEMPLATES",
    "TEMPLATES",
    "Grounding",
    "Template",
    "TemplateParams",
    "load_template_params",
    "template_for",
]
