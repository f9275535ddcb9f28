"""Line quality: gauge studies (msa), control charts for drift (charts), golden units and the gates that
keep production runs off a station that is not trusted (docs/quality.md). On top of results/; the unit
lifecycle (stations/production.py) asks the gates before a run, for the command line and the panel."""
