"""``friction-arm reproduce``: the study's reference results, recomputed."""

from ..files import write_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'reproduce', help='recompute a reference result of the study',
        description="table3: the four limit cycles of the study's Table 3 by shooting, beside "
                    "the study's amplitude and period with the relative error.")
    parser.add_argument('what', choices=['table3'], help='which result')
    parser.add_argument('--json', metavar='FILE', help='write the rows as JSON')
    parser.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.reference import format_table3, reproduce_table3

    rows = reproduce_table3()
    if args.json:
        write_json(args.json, {'rows': rows})
    print(format_table3(rows))
    worst = max(max(r['relative_error'].values()) for r in rows)
    print(f'largest relative error against the study: {worst:.2%}')
    return 0
