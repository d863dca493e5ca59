"""Tools around the runtime: ``ddc bench`` (speed ratios), ``ddc check`` (numerical self-checks) and ``ddc demo``
(the stack on an embedded default)."""
