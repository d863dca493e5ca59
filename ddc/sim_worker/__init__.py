"""sim_worker."""
