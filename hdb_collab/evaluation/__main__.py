from hdb_collab.evaluation.cli import main

raise SystemExit(main())
