from vscli.cli.main import main

main()
