"""The G1's DDS side: unitree_hg types (`unitree_hg`), their wire bytes (`wire`), conversion to the project's
messages (`convert`) and the CycloneDDS transport (`transport`). Importing this package opens nothing."""
