from siwnet.main import main

raise SystemExit(main())
