/*
 * The step-program checker: every field of a program is checked against the arrays'
 * sizes before anything runs. The rules come from the operand table of avis_abi.h
 * (generated from cosim/fmu/abi.py); cosim.fmu.native.check_program is the same code in
 * Python, with the same messages, and tests/test_abi.py holds the two to each other.
 *
 * Sizes are computed without overflow: a size factor is compared with the array's
 * length before it is added to or multiplied in, and a product is bounded by a
 * division. Offsets are int64 from the slave's code array, so any value may come.
 */
#include <stdio.h>

#include "avis_abi.h"
#include "avis_program.h"

static const AvisOp *find_op(long long code)
{
    int i;
    for (i = 0; i < N_OPS; i++)
        if (AVIS_OPS[i].code == code) return &AVIS_OPS[i];
    return NULL;
}

static int check_op(long long i, const long long *o, size_t nw, size_t nv, char *msg,
                    size_t n)
{
    const AvisOp *op = find_op(o[0]);
    unsigned long long off[4], len[4];
    int j, k;
    if (op == NULL) {
        snprintf(msg, n, "operation %lld: unknown opcode %lld", i, o[0]);
        return 0;
    }
    for (k = op->n_fields + 1; k < OP_WIDTH; k++)
        if (o[k] != 0) {
            snprintf(msg, n, "operation %lld (%s): field %d = %lld is not one of %s's; "
                     "expected 0", i, op->name, k, o[k], op->name);
            return 0;
        }
    for (j = 0; j < op->n_operands; j++) {
        const AvisOperand *x = &op->operand[j];
        unsigned long long limit = x->space == 'W' ? nw : nv, cnt = 1;
        const char *name = op->field[x->offset - 1];
        const char *space = x->space == 'W' ? "block" : "value array";
        long long a = o[x->offset];
        for (k = 0; k < x->n_size; k++) {
            long long v = o[x->size_field[k]];
            unsigned long long f;
            if (v < 0) {
                snprintf(msg, n, "operation %lld (%s): %s = %lld is negative", i, op->name,
                         op->field[x->size_field[k] - 1], v);
                return 0;
            }
            /* v <= limit first, so v + plus cannot overflow; then cnt * f <= limit */
            f = (unsigned long long)v + (unsigned long long)x->size_plus[k];
            if ((unsigned long long)v > limit || (cnt != 0 && f > limit / cnt)) {
                snprintf(msg, n, "operation %lld (%s): %s spans more elements than the %s "
                         "of %llu holds", i, op->name, name, space, limit);
                return 0;
            }
            cnt *= f;
        }
        if (!(a >= 0 && (unsigned long long)a <= limit && cnt <= limit - (unsigned long long)a)) {
            snprintf(msg, n, "operation %lld (%s): %s = %lld with %llu elements is outside "
                     "the %s of %llu", i, op->name, name, a, cnt, space, limit);
            return 0;
        }
        if (x->write && x->space == 'W' && a < NATIVE_HEADER) {
            snprintf(msg, n, "operation %lld (%s): %s = %lld writes into the block's header "
                     "of %d", i, op->name, name, a, NATIVE_HEADER);
            return 0;
        }
        off[j] = (unsigned long long)a;
        len[j] = cnt;
    }
    for (j = 1; j < op->n_operands; j++) {     /* operand 0 is the destination */
        const AvisOperand *x = &op->operand[j];
        int apart = off[j] + len[j] <= off[0] || off[0] + len[0] <= off[j];
        if (x->space == op->operand[0].space &&
            !(x->overlap == AVIS_ANY || apart ||
              (x->overlap == AVIS_ELEMENTWISE && off[j] == off[0]))) {
            snprintf(msg, n, "operation %lld (%s): %s overlaps the destination %s", i,
                     op->name, op->field[x->offset - 1], op->field[op->operand[0].offset - 1]);
            return 0;
        }
    }
    return 1;
}

int avis_check_program(const long long *code, size_t n_code, size_t n_block,
                       size_t n_values, char *msg, size_t n)
{
    long long nops, i;
    size_t cap;
    if (n_code < CODE_HEADER) {
        snprintf(msg, n, "a code array of %zu entries; expected at least %d", n_code,
                 CODE_HEADER);
        return 0;
    }
    if (code[0] != CODE_VERSION) {
        snprintf(msg, n, "code version %lld; expected %d", code[0], CODE_VERSION);
        return 0;
    }
    nops = code[1];
    cap = (n_code - CODE_HEADER) / OP_WIDTH;
    if (nops < 1 || (unsigned long long)nops > cap) {
        snprintf(msg, n, "%lld operations; expected 1 to %zu", nops, cap);
        return 0;
    }
    for (i = 0; i < nops; i++)
        if (!check_op(i, code + CODE_HEADER + i * OP_WIDTH, n_block, n_values, msg, n))
            return 0;
    return 1;
}
