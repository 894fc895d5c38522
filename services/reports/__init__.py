"""Reports of offline and live runs: MCAP run logs, metrics tables, side-by-side plots, paper A's bench.

- ``runlog``   a SimulationResult as an MCAP session (the channels of a live one) and back
- ``summary``  the figures of merit of a run (windows and signals; numbers from services.control.metrics)
- ``plots``    PNGs: speed, torque, i_q, phase-current spectrum, one column per run
- ``report``   ``empc report``: the above for a list of MCAP files
- ``bench``    ``empc bench pmsm``: Table 5, the step test and the load test beside paper A's numbers
"""
