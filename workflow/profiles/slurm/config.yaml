# SLURM clusters: `make setup-slurm` (or pip install -c workflow/envs/slurm-constraints.txt '.[slurm]'),
# then, on the login node:
#   .venv/bin/snakemake --profile workflow/profiles/slurm --configfile config/liver.yaml
# Each job asks for the mem_mb and runtime that liverstudy.study.resources estimates for its run
# (a model fitted to measured jobs, times the `resources` config section's safety factors), and its
# rule's threads as --cpus-per-task; perfuse and grow run that many MPI ranks (mpirun inside the
# allocation). Tested on a one-node cluster by `make test-slurm` (tests/test_slurm.py).
executor: slurm
jobs: 100
printshellcmds: true
show-failed-logs: true          # a failed job's log (the liverstudy error) is printed by Snakemake
rerun-incomplete: true
rerun-triggers: [mtime, params, input, code]
latency-wait: 60
retries: 1                      # a second attempt asks for twice the memory and time
# Memory of one compute node [MB]: a job estimated above it stops the study before submission.
# Set it to your partition's (sinfo -o "%P %m"); --config on the command line replaces this line.
config:
  - "resources={node_mem_mb: 190000}"
# Account and partition, if your cluster wants them (else SLURM's defaults for your user):
# default-resources:
#   slurm_account: "your_account"
#   slurm_partition: "your_partition"
