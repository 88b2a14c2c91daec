"""Studies: a grid of runs (:mod:`.spec`, :mod:`.cell`, :mod:`.runner`), their summary
(:mod:`.summary`) and the paper's reproduction (:mod:`.reproduce`, :mod:`.claims`,
:mod:`.evidence`, :mod:`.figures`, :mod:`.report`).
"""
