"""Not yet available."""


def add_arguments(parser):
    pass


def run(args):
    print("egodepth: this command is not yet available")
    return 0
