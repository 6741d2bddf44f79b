import sys

from npfield_wb.cli import main

sys.exit(main())
