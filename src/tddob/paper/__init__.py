"""The paper's reproduction (the main job): Jung, Bae & Tomizuka's Sections V and VI.

* :mod:`tddob.paper.runs`: the paper's constants (q0, goal, gains, friction) and runs;
* :mod:`tddob.paper.loops`: the paper's loops for the analysis;
* :mod:`tddob.paper.frequency`: their frequency-domain numbers;
* :mod:`tddob.paper.claims`: the words of a claim's verdict;
* :mod:`tddob.paper.noise_study`, :mod:`tddob.paper.section6`,
  :mod:`tddob.paper.large_amplitude`: the studies behind C7, C8 and the limit cycle;
* :mod:`tddob.paper.report`: claims, figures, REPORT.md;
* :mod:`tddob.paper.reproduce`: ``reproduce(out)``, all of it.

The toolkit never imports this package (a test walks the imports); the constants of
:mod:`tddob.paper.runs` are re-exported here (``tddob.paper.run_paper``, ``tddob.paper.KP``).
"""

from tddob.paper.runs import (
    FC,
    FV,
    HORIZON,
    KD,
    KP,
    LONG_HORIZON,
    Q0,
    Q_GOAL,
    RUNS,
    PaperRun,
    build_run,
    default_substeps,
    paper_mhat,
    paper_robot,
    run_keys,
    run_paper,
    safe_alpha,
    scenario,
    steps,
)

__all__ = ["Q0", "Q_GOAL", "KP", "KD", "FC", "FV", "HORIZON", "LONG_HORIZON", "PaperRun",
           "RUNS", "run_keys", "default_substeps", "paper_robot", "paper_mhat", "build_run",
           "run_paper", "scenario", "steps", "safe_alpha"]
