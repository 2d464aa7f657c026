from hgcli.cli import main

main()
