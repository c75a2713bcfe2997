"""Self-checks and solutions of the course's exercises.

- :mod:`solutions.checks`: the functions the exercise cells call, ``checks.<name>(answer, ...)``;
  each prints whether the answer is right (or that it is not done yet, for ``None``).
- ``lessonNN``: worked solutions of the exercises of notebook ``NN``, as functions that return the
  answers the checks expect (and, for the open exercises, the numbers the discussion quotes).

The notebooks import this package as ``from solutions import checks``: they run from
``notebooks/``, which is the folder that holds it.
"""
