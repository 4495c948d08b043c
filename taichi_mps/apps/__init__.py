"""The command-line apps and the jobs they launch: run, resume, sweep, ensemble, study, bench, report."""
