import sys

from app.grpc.server import main

sys.exit(main())
