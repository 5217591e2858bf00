from orca_ctrl.cli import main

main()
