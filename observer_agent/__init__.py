"""observer_agent."""
