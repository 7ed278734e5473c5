from siwnet.commands.main import main

raise SystemExit(main())
