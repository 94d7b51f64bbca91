from fsi_cli.cli import main

main()
