"""The arms study: does the sensor-free impact estimate help a policy?

``python -m studies.arms`` (``quadimpact-study``) runs it. Its modules form a DAG, none
importing another that imports it back:

design.py   arms, ablations, the preregistered hypothesis, defaults, configs, score caches
archive.py  the runs kept in git (results/study/runs): archive, restore, recover; timings
figures.py  the frame strip of a policy reacting to an obstacle it hit
report.py   the table, tests, targets and learning curves (reads archive's timings)
ladder_score.py   the ladder design: its runs scored per level, its baselines
ladder_report.py  the ladder design's report: levels reached, success per level, tests
run.py      the command: train, score, report, status (both designs); local processes or Ray
"""
