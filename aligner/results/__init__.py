"""The estimate every method returns (EstimateResult, its JSON and series), its printed summary, its figures and its provenance."""
