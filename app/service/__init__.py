"""The service layer shared by the REST routes, the gRPC servicer and the workers."""
