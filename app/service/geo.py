"""Geographic helpers of the service: they live in the library (:mod:`dttgf_core.geo`),
so the CLI and notebooks project and measure exactly as the service does."""

from dttgf_core.geo import geodesic_length, geodesic_plan, project, route_length

__all__ = ["geodesic_length", "geodesic_plan", "project", "route_length"]
