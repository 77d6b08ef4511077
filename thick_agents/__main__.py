from thick_agents.cli import main

raise SystemExit(main())
