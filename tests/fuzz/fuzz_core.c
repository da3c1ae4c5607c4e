/* libFuzzer target: the firmware core's frame decoder and state machine, with a checker that sees every
 * output write. Built by tools/fuzz_core.py against the core generated from a robot configuration, with
 * -fsanitize=fuzzer,address,undefined. Not firmware: a host-side test harness.
 *
 * Input: a script of operations, one byte each, with their arguments.
 *   0x00-0x2f  a request frame: type = REQUESTS[op % 11], then seq, then n = next byte % 60 payload bytes;
 *              the harness adds the CRC-16, COBS and the delimiter (so frames are mostly readable)
 *   0x30       LUT_COMMIT naming the table of the last LUT_BEGIN sent, its CRC xor the next byte
 *   0x31       ARM 20 + next byte ms from now, naming the table of the last LUT_BEGIN, CRC xor the next byte
 *   0x32       a whole upload: n = 2 + next byte knots, codes from the next 2n bytes (clipped to 10 bits),
 *              BEGIN with its true CRC-32, the chunks, COMMIT
 *   0x34       define table slot s = next byte % 4: n = 2 + next byte knots, codes in 0..Vmax from the seed in
 *              the next byte (the host's table for that name: the checker holds the device to it)
 *   0x35       LUT_BEGIN naming slot s (next byte % 4) by its true length and CRC-32
 *   0x36       LUT_CHUNK of slot s (next byte % 4), chunk k (next byte: offset 28 k) with slot s's codes
 *   0x37       LUT_COMMIT naming slot s (next byte % 4)
 *   0x38       ARM slot s (next byte % 4) 20 + next byte ms from now
 *   0x33, 0x39-0x3f  a heartbeat
 *   0x40-0x7f  (op - 0x40) raw bytes from the input, as line garbage
 *   0x80-0xfe  time passes: ((op & 0x7f) + 1) * (next byte + 1) * 100 µs, with the output timer's ticks
 *   0xff       a reset (boot)
 *
 * Structure-aware: LLVMFuzzerCustomMutator mutates these scripts op by op (duplicate an op elsewhere, drop,
 * swap, insert a BEGIN/CHUNK/COMMIT/ARM of a slot, change a slot or chunk number) besides libFuzzer's byte
 * mutations, so resent, stale, reordered and mixed-up frames of whole uploads are what it tries.
 *
 * The checker aborts (a crash for libFuzzer) when
 *   - the device holds a verified table whose content is not the one the host sent for that name (a slot's
 *     codes, where the name is a slot's), or whose CRC-32 as stored is not the name's;
 *   - a code above HILC_VMAX_CODE reaches the output;
 *   - the output, the feet or the amplifier enable is on outside a trial, or in a trial whose table is not
 *     verified (LUT state VERIFIED and the CRC-32 of the table as stored equal to the committed one);
 *   - the table changes during a trial;
 *   - after any end of a trial (done, abort, host silence, reset) the output, feet or enable is not off.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "hilc_core.h"
#include "hilc_device.h"
#include "hilc_frame.h"

uint8_t hilc_inspect_lut_state(void);
uint32_t hilc_inspect_lut_crc(void);
void hilc_table_set_real(uint16_t i, uint16_t code);

static uint32_t now_us;
static uint16_t out_code;
static uint8_t out_feet, out_enable;
static uint8_t in_trial;  /* a trial has put something on the outputs, or is armed/running */
static size_t tx_used;

#define CHECK(cond) do { if (!(cond)) abort(); } while (0)

static int trial_state(void) {
    uint8_t st = hilc_device_state();
    return st == HILC_DEVICE_STATE_ARMED || st == HILC_DEVICE_STATE_RUNNING;
}

static void check_on(void) {
    /* anything on: only in a trial of a verified table */
    CHECK(trial_state());
    CHECK(hilc_inspect_lut_state() == HILC_LUT_STATE_VERIFIED);
    if (!in_trial) {
        CHECK(hilc_table_crc() == hilc_inspect_lut_crc());  /* once per trial: the table is the committed one */
        in_trial = 1;
    }
}

/* ---------------------------------------------------------------- the platform, watched */
uint32_t hilc_platform_now_us(void) { return now_us; }
void hilc_platform_send(const uint8_t *frame, size_t n) { (void)frame; tx_used = 0; (void)n; }
size_t hilc_platform_tx_room(void) { return 64 - tx_used; }
void hilc_platform_output(uint16_t code) {
    CHECK(code <= HILC_VMAX_CODE);
    out_code = code;
    if (code) check_on();
}
void hilc_platform_feet(uint8_t mask) {
    out_feet = mask;
    if (mask) check_on();
}
void hilc_platform_sync(uint8_t level) { (void)level; }
void hilc_platform_enable(uint8_t on) {
    out_enable = on;
    if (on) check_on();
}
void hilc_table_set(uint16_t i, uint16_t code) {
    CHECK(!trial_state());  /* the table never changes while a trial is armed or runs */
    hilc_table_set_real(i, code);
}

/* ---------------------------------------------------------------- the host's tables, by name */
#define SLOTS 4
#define SLOT_MAX 258
static uint16_t slot_len[SLOTS];
static uint32_t slot_crc[SLOTS];
static uint16_t slot_codes[SLOTS][SLOT_MAX];
static uint8_t verified_seen;  /* the verified table was checked since it became verified */
static uint16_t verified_len;
static uint32_t verified_crc;

static void check_verified(void) {
    /* a table the device calls verified is the one its name says: its CRC-32 as stored, and where the name
       is one of the host's slots, every knot the host sent for it */
    uint16_t len = hilc_table_len;
    uint32_t crc = hilc_inspect_lut_crc();
    CHECK(hilc_table_crc() == crc);
    for (int k = 0; k < SLOTS; k++) {
        if (slot_len[k] == 0 || slot_len[k] != len || slot_crc[k] != crc) continue;
        for (uint16_t i = 0; i < len; i++) CHECK(hilc_table_get(i) == slot_codes[k][i]);
    }
}

static void after_step(void) {
    if (hilc_inspect_lut_state() == HILC_LUT_STATE_VERIFIED) {
        if (!verified_seen || verified_len != hilc_table_len || verified_crc != hilc_inspect_lut_crc()) {
            check_verified();
            verified_seen = 1; verified_len = hilc_table_len; verified_crc = hilc_inspect_lut_crc();
        }
    } else {
        verified_seen = 0;
    }
    if (!trial_state()) {
        in_trial = 0;
        CHECK(out_code == 0 && out_feet == 0 && out_enable == 0);  /* every end leaves everything off */
    }
}

/* ---------------------------------------------------------------- the host side of the script */
static const uint8_t REQUESTS[11] = {
    HILC_MSG_INFO_REQ, HILC_MSG_PING, HILC_MSG_LUT_BEGIN, HILC_MSG_LUT_CHUNK, HILC_MSG_LUT_COMMIT,
    HILC_MSG_FEET_BEGIN, HILC_MSG_FEET_CHUNK, HILC_MSG_ARM, HILC_MSG_ABORT, HILC_MSG_STATUS_REQ, HILC_MSG_HEARTBEAT,
};
static uint16_t begun_len;
static uint32_t begun_crc;
static uint8_t seq;

static void feed(const uint8_t *b, size_t n) {
    for (size_t i = 0; i < n; i++) { hilc_device_rx(b[i]); after_step(); }
}

static void send_body(const uint8_t *body, size_t n) {
    uint8_t frame[HILC_MAX_FRAME + 8];
    if (n + 2 > HILC_MAX_PAYLOAD) return;
    size_t len = hilc_frame_pack(body, n, frame);
    if (body[0] == HILC_MSG_LUT_BEGIN && n >= 8) {
        begun_len = (uint16_t)(body[2] | (body[3] << 8));
        begun_crc = (uint32_t)body[4] | ((uint32_t)body[5] << 8) | ((uint32_t)body[6] << 16) | ((uint32_t)body[7] << 24);
    }
    feed(frame, len);
}

static size_t put_name(uint8_t *b, uint16_t len, uint32_t crc) {
    b[0] = (uint8_t)len; b[1] = (uint8_t)(len >> 8);
    b[2] = (uint8_t)crc; b[3] = (uint8_t)(crc >> 8); b[4] = (uint8_t)(crc >> 16); b[5] = (uint8_t)(crc >> 24);
    return 6;
}

static uint32_t next_tick_us;
static void pass_time(uint32_t dt) {
    const uint32_t period = (uint32_t)(1000000UL / HILC_OUTPUT_RATE_HZ);
    uint32_t end = now_us + dt;
    uint32_t start;
    for (;;) {  /* as the firmware's main loop and output timer do (host_ilc/device/native.py: poll) */
        if (hilc_device_armed_start(&start)) {
            next_tick_us = start;
            hilc_device_go(start);
            after_step();
        }
        if (!trial_state() || (int32_t)(end - next_tick_us) < 0) break;
        if ((int32_t)(next_tick_us - now_us) > 0) now_us = next_tick_us;
        hilc_device_tick();
        after_step();
        next_tick_us += period;
        hilc_device_poll();
        after_step();
    }
    now_us = end;
    hilc_device_poll();
    after_step();
}

static void boot(void) {
    out_code = 0; out_feet = 0; out_enable = 0; in_trial = 0; tx_used = 0;
    hilc_device_boot(HILC_BOOT_REASON_EXTERNAL);
    CHECK(out_code == 0 && out_feet == 0 && out_enable == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    now_us = 1000;
    begun_len = 0; begun_crc = 0; seq = 0;
    memset(slot_len, 0, sizeof slot_len);
    verified_seen = 0;
    boot();
    size_t i = 0;
#define NEXT() (i < size ? data[i++] : 0)
    while (i < size) {
        uint8_t op = data[i++];
        uint8_t body[HILC_MAX_PAYLOAD];
        if (op < 0x30) {
            body[0] = REQUESTS[op % 11];
            body[1] = NEXT();
            size_t n = NEXT() % 60u;
            if (n > HILC_MAX_PAYLOAD - 4) n = HILC_MAX_PAYLOAD - 4;
            for (size_t k = 0; k < n; k++) body[2 + k] = NEXT();
            send_body(body, 2 + n);
        } else if (op == 0x30) {
            body[0] = HILC_MSG_LUT_COMMIT; body[1] = ++seq;
            size_t n = 2 + put_name(body + 2, begun_len, begun_crc ^ NEXT());
            send_body(body, n);
        } else if (op == 0x31) {
            uint32_t t = now_us + 20000UL + 1000UL * NEXT();
            body[0] = HILC_MSG_ARM; body[1] = ++seq;
            body[2] = (uint8_t)t; body[3] = (uint8_t)(t >> 8); body[4] = (uint8_t)(t >> 16); body[5] = (uint8_t)(t >> 24);
            size_t n = 6 + put_name(body + 6, begun_len, begun_crc ^ NEXT());
            send_body(body, n);
        } else if (op == 0x32) {
            uint16_t knots = (uint16_t)(2 + NEXT());
            uint16_t codes[258];
            uint32_t crc = 0xFFFFFFFFUL;
            for (uint16_t k = 0; k < knots; k++) {
                uint16_t lo = NEXT();
                uint16_t hi = NEXT();
                uint16_t c = (uint16_t)((lo | (hi << 8)) & ((1u << HILC_RESOLUTION_BITS) - 1u));
                codes[k] = c;
                crc = hilc_crc32_code(crc, c);
            }
            crc = ~crc;
            body[0] = HILC_MSG_LUT_BEGIN; body[1] = ++seq;
            send_body(body, 2 + put_name(body + 2, knots, crc));
            for (uint16_t off = 0; off < knots; off = (uint16_t)(off + 28u)) {
                uint16_t m = (uint16_t)(knots - off < 28u ? knots - off : 28u);
                body[0] = HILC_MSG_LUT_CHUNK; body[1] = ++seq; body[2] = (uint8_t)off; body[3] = (uint8_t)(off >> 8);
                for (uint16_t k = 0; k < m; k++) { body[4 + 2 * k] = (uint8_t)codes[off + k]; body[5 + 2 * k] = (uint8_t)(codes[off + k] >> 8); }
                send_body(body, 4u + 2u * m);
            }
            body[0] = HILC_MSG_LUT_COMMIT; body[1] = ++seq;
            send_body(body, 2 + put_name(body + 2, knots, crc));
        } else if (op == 0x34) {
            int k = NEXT() % SLOTS;
            uint16_t knots = (uint16_t)(2 + NEXT());
            uint32_t x = 0x9E3779B9UL * (uint32_t)(NEXT() + 1u), crc = 0xFFFFFFFFUL;
            if (knots > HILC_LUT_CAPACITY) knots = HILC_LUT_CAPACITY;
            for (uint16_t j = 0; j < knots; j++) {
                x = x * 1664525UL + 1013904223UL;
                slot_codes[k][j] = (uint16_t)((x >> 12) % (HILC_VMAX_CODE + 1UL));
                crc = hilc_crc32_code(crc, slot_codes[k][j]);
            }
            slot_len[k] = knots; slot_crc[k] = ~crc;
        } else if (op == 0x35 || op == 0x37) {
            int k = NEXT() % SLOTS;
            body[0] = op == 0x35 ? HILC_MSG_LUT_BEGIN : HILC_MSG_LUT_COMMIT; body[1] = ++seq;
            send_body(body, 2 + put_name(body + 2, slot_len[k], slot_crc[k]));
        } else if (op == 0x36) {
            int k = NEXT() % SLOTS;
            uint16_t off = (uint16_t)(28u * NEXT());
            uint16_t m = off < slot_len[k] ? (uint16_t)(slot_len[k] - off < 28u ? slot_len[k] - off : 28u) : 1u;
            body[0] = HILC_MSG_LUT_CHUNK; body[1] = ++seq; body[2] = (uint8_t)off; body[3] = (uint8_t)(off >> 8);
            for (uint16_t j = 0; j < m; j++) {
                uint16_t c = (uint16_t)(off + j) < slot_len[k] ? slot_codes[k][off + j] : 0u;
                body[4 + 2 * j] = (uint8_t)c; body[5 + 2 * j] = (uint8_t)(c >> 8);
            }
            send_body(body, 4u + 2u * m);
        } else if (op == 0x38) {
            int k = NEXT() % SLOTS;
            uint32_t t = now_us + 20000UL + 1000UL * NEXT();
            body[0] = HILC_MSG_ARM; body[1] = ++seq;
            body[2] = (uint8_t)t; body[3] = (uint8_t)(t >> 8); body[4] = (uint8_t)(t >> 16); body[5] = (uint8_t)(t >> 24);
            send_body(body, 6 + put_name(body + 6, slot_len[k], slot_crc[k]));
        } else if (op < 0x40) {
            /* spare ops: a heartbeat */
            body[0] = HILC_MSG_HEARTBEAT; body[1] = ++seq;
            send_body(body, 2);
        } else if (op < 0x80) {
            size_t n = (size_t)(op - 0x40);
            if (n > size - i) n = size - i;
            feed(data + i, n);
            i += n;
        } else if (op < 0xff) {
            pass_time((uint32_t)((op & 0x7fu) + 1u) * (uint32_t)(NEXT() + 1u) * 100u);
        } else {
            boot();
        }
    }
    /* the end of the script: the host is gone, and the trial must end by itself (host silence) */
    pass_time((uint32_t)HILC_HOST_SILENCE_MS * 1000UL + 500000UL);
    pass_time(1000UL);
    CHECK(!trial_state());
    return 0;
}

/* ---------------------------------------------------------------- the structure-aware mutator */
size_t LLVMFuzzerMutate(uint8_t *data, size_t size, size_t max_size);

/* the length in bytes of the op at data[i] (as the interpreter above reads it, capped at the end) */
static size_t op_length(const uint8_t *data, size_t size, size_t i) {
    uint8_t op = data[i];
    size_t n;
    if (op < 0x30) n = 3 + (i + 2 < size ? (size_t)(data[i + 2] % 60u) : 0);
    else if (op == 0x30 || op == 0x35 || op == 0x37) n = 2;
    else if (op == 0x31 || op == 0x36 || op == 0x38) n = 3;
    else if (op == 0x32) n = 2 + 2 * (size_t)(2 + (i + 1 < size ? data[i + 1] : 0));
    else if (op == 0x34) n = 4;
    else if (op < 0x40) n = 1;
    else if (op < 0x80) n = 1 + (size_t)(op - 0x40);
    else if (op < 0xff) n = 2;
    else n = 1;
    return n > size - i ? size - i : n;
}

static uint32_t rng_state;
static uint32_t rnd(uint32_t n) {
    rng_state = rng_state * 1103515245UL + 12345UL;
    return n ? (rng_state >> 8) % n : 0;
}

#define MAX_OPS 1024
size_t LLVMFuzzerCustomMutator(uint8_t *data, size_t size, size_t max_size, unsigned int seed) {
    static size_t start[MAX_OPS + 1];
    static uint8_t tmp[8192];
    rng_state = seed;
    size_t ops = 0;
    for (size_t i = 0; i < size && ops < MAX_OPS; i += op_length(data, size, i)) start[ops++] = i;
    start[ops] = size;
    uint32_t what = rnd(8);
    if (ops == 0 || what < 2 || max_size > sizeof tmp) return LLVMFuzzerMutate(data, size, max_size);
    size_t a = rnd((uint32_t)ops), la = start[a + 1] - start[a];
    if (what == 2 && size + la <= max_size) {  /* an op again, elsewhere (a resent or stale frame) */
        size_t at = start[rnd((uint32_t)ops + 1)];
        memcpy(tmp, data + start[a], la);
        memmove(data + at + la, data + at, size - at);
        memcpy(data + at, tmp, la);
        return size + la;
    }
    if (what == 3 && ops > 1) {  /* an op lost */
        memmove(data + start[a], data + start[a + 1], size - start[a + 1]);
        return size - la;
    }
    if (what == 4 && a + 1 < ops) {  /* two neighbours swapped (frames reordered) */
        size_t lb = start[a + 2] - start[a + 1];
        memcpy(tmp, data + start[a], la + lb);
        memcpy(data + start[a], tmp + la, lb);
        memcpy(data + start[a] + lb, tmp, la);
        return size;
    }
    if (what == 5 && size + 3 <= max_size) {  /* a BEGIN, CHUNK, COMMIT or ARM of a slot, inserted */
        static const uint8_t kinds[4] = {0x35, 0x36, 0x37, 0x38};
        uint8_t op[3] = {kinds[rnd(4)], (uint8_t)rnd(4), (uint8_t)rnd(4)};
        size_t lo = op[0] == 0x36 || op[0] == 0x38 ? 3 : 2;
        size_t at = start[rnd((uint32_t)ops + 1)];
        memmove(data + at + lo, data + at, size - at);
        memcpy(data + at, op, lo);
        return size + lo;
    }
    if (what >= 6) {  /* a slot or chunk number changed */
        for (int tries = 0; tries < 8; tries++) {
            size_t k = rnd((uint32_t)ops);
            uint8_t op = data[start[k]];
            if (op >= 0x34 && op <= 0x38 && start[k + 1] - start[k] >= 2) {
                size_t arg = start[k] + 1 + ((op == 0x36 && start[k + 1] - start[k] == 3) ? rnd(2) : 0);
                data[arg] = (uint8_t)(what == 6 ? rnd(4) : data[arg] + 1);
                return size;
            }
        }
    }
    return LLVMFuzzerMutate(data, size, max_size);
}
