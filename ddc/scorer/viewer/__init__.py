"""The Rerun views: `rerun_view` (the logger of one robot: scene, CoM, capture point, support, plots), `cli`
(``ddc view``, the live view of a robot stream over Zenoh) and `live` (the scoring run's recording)."""
