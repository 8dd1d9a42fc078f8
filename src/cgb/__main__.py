from cgb.cli import main

main()
