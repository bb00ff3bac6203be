"""The chaos soak (issue 15): router, generators and detector workers as processes, killed at random, and an
outside account of every step sent (sent_log, ledger, cluster, faults, run)."""
