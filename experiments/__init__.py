"""Studies, ablations and diagnoses: they use the product (bevfg, network, graph); the product never imports them."""
