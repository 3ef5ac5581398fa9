"""Sweeps and table reproduction on Ray Tune: each trial is an ordinary run folder.

    plumetrace reproduce table2 --seeds 5 --out out/table2     # the five learners x 5 seeds, N = 2
    plumetrace reproduce table3 --seeds 5 --out out/table3     # ADDRQN at N = 1..5 x 5 seeds

``stats`` holds the interval arithmetic, ``reproduce`` the plan, the trial and the Ray Tune
sweep, ``tables`` the Markdown table and the learning-curve figure (files only), ``outputs`` the
files a sweep folder is left with (the subcommand is plumetrace.cli.reproduce).
"""
