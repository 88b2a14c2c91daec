"""``lccfw.learner``: a stable import path. Its names now live in :mod:`lccfw.learners.base`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.learners.base import Candidate, Learner, LearnerOptions

__all__ = ["Learner", "LearnerOptions", "Candidate"]
