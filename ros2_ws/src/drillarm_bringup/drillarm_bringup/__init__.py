"""drillarm launcher, composed layouts, MCAP recorder node, bag repair, bag replay analysis and
the SPEC 6 metrics. The paper reproduction is in drillarm_sim: it uses the launcher, and this
package never imports it (import contract in .importlinter)."""
