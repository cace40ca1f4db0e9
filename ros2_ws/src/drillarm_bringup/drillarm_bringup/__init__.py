"""drillarm launcher, MCAP recorder node, bag replay analysis and the paper reproduction."""
