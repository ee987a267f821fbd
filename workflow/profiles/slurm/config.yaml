# SLURM clusters: pip install 'snakemake-executor-plugin-slurm' (make setup does not),
# then `snakemake --profile workflow/profiles/slurm`. Adjust account/partition below.
# Each rule's `threads:` becomes --cpus-per-task; DOLFINx steps may use MPI (tasks).
executor: slurm
jobs: 100
printshellcmds: true
rerun-incomplete: true
rerun-triggers: [mtime, params, input, code]
latency-wait: 60
retries: 1
default-resources:
  slurm_account: "your_account"
  slurm_partition: "standard"
  runtime: 120          # minutes
  mem_mb: 8000
set-resources:
  trees:
    runtime: 240
    mem_mb: 16000
  homogenize:
    mem_mb: 16000
  perfuse:
    mem_mb: 32000
  grow:
    runtime: 720
    mem_mb: 32000
