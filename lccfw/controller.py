"""``lccfw.controller``: a stable import path. Its names now live in :mod:`lccfw.controllers.base`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.controllers.base import ROLES, Controller, Layer, LayerContext, LayerOptions

__all__ = ["Layer", "LayerContext", "LayerOptions", "Controller", "ROLES"]
