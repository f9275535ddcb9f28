"""Line quality: gauge studies (msa), control charts for drift (charts), golden units and the gates that
keep production runs off a station that is not trusted (docs/quality.md). On top of results/; the
station's command line and panel call the gates before a run."""
