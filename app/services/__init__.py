"""Service layer: the service's behaviour, between thin routers and repositories / the library."""
