"""The launcher: supervision, the router, the fleet's observer and its reports."""
