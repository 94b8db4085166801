"""Human-aware control: capsule geometry and clearance, and a sampling-based controller that uses forecasts."""
