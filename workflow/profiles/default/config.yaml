# Local runs: `snakemake --profile workflow/profiles/default` (what `make study` does).
cores: 2
printshellcmds: true
keep-going: false
rerun-incomplete: true
rerun-triggers: [mtime, params, input, code]
show-failed-logs: true
latency-wait: 5
