from scapecap.cli import main

main()
