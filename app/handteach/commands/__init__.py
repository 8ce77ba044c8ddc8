"""Subcommands of the ``handteach`` command line: add_arguments(parser) and run(args) each.

Modules here must keep their top-level imports light (argparse, stdlib); heavy imports go
inside run().
"""
