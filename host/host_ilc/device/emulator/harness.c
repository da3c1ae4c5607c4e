/*
 * host-ilc emulator harness: runs the generated UNO firmware (the exact ELF a user flashes) in simavr.
 *
 * - loads the ELF as an atmega328p at 16 MHz;
 * - paces it to the wall clock, or to `--speed` times it (0: as fast as the host can), with an
 *   optional clock error in ppm (`--clock-ppm`: the AVR's clock runs 1 + ppm * 1e-6 times the host's);
 * - bridges UART0 to a pseudo-terminal whose path it prints on stdout ("pty /dev/pts/N"); opening
 *   the terminal resets the AVR, as DTR does on an UNO (`--no-reset-on-open` to turn it off);
 * - records, with cycle timestamps, every write of the amplifier output register (OCR1A or OCR1B, or
 *   the DAC register of an MCP4725 modelled on the I2C bus),
 *   every change of PORTB/C/D (feet and sync pins), the start of Timer0 (the origin of micros()),
 *   resets, and the pending/enter/exit cycles of the output-rate interrupt (`--log FILE`);
 * - with `--bootloader FILE.hex` (Optiboot, as on an UNO), loads it at its address and starts there at
 *   every reset (the BOOTRST fuse, a 512-byte boot section); the ELF is then optional (empty flash), and
 *   the bootloader writes the flash itself (SPM), so avrdude can upload through the pseudo-terminal;
 * - takes commands, one per line, from `--control-fd N`: "reset" (external reset), "hang" (the CPU
 *   spins with interrupts off), "spin" (the main program spins, interrupts stay as they are),
 *   "stack" (record the stack's deepest use so far), "mark" (log M now and flush: a barrier), "poke ADDR VALUE" (write one byte of the data space,
 *   hex, as a flipped RAM cell would: the tests' way past the firmware's own checks), "quit". End of file
 *   on the control fd quits too (the parent is gone).
 *
 * Build: gcc -O2 harness.c $(pkg-config --cflags --libs simavrparts simavr) -lelf -lpthread -lutil
 *
 * Log format (text, one record per line, cycles are the AVR's 16 MHz cycles since power-on):
 *   # comment
 *   B <cycle> <power|external|watchdog>   reset (the firmware starts again)
 *   T <cycle>                             Timer0 started: micros() = floor((cycle - T) / 64) * 4
 *   O <cycle> <code>                      the output register was written with <code>
 *   D <cycle> <code> <pd>                 the MCP4725's output register was set (--dac-address)
 *   E <cycle> <code>                      the MCP4725's EEPROM (power-up code) was written
 *   P <cycle> <B|C|D> <value>             the port's output register changed to <value>
 *   R <cycle> <B|C|D> <value>             the port's data-direction register changed to <value>
 *   C <cycle> <TCCR1A|TCCR1B|ICR1> <value>  Timer1 (the PWM) was configured
 *   I <vector> <pending> <enter> <exit>   one run of the output-rate interrupt
 *   H <cycle> <hang|spin>                 a hang was injected
 *   K <cycle> <free> <used>               stack: bytes above the static data never reached, and the deepest
 *                                         use (--stack-paint-start _end; on "stack" and at exit)
 *   S <cycle> <wall_s> <speed>            a status line every second of AVR time
 *   L <cycle> <lag_ms>                    the run fell more than 1 ms behind the pace here (host too busy)
 *   W <cycle> <addr> <value>              a byte of the data space was poked (hex; "poke")
 *   M <cycle>                             "mark": every record before it is in the file (a barrier)
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/inotify.h>
#include <sys/prctl.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_extint.h"
#include "avr_ioport.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_core.h"
#include "sim_elf.h"
#include "sim_interrupts.h"
#include "sim_io.h"
#include "sim_irq.h"

#define F_CPU_HZ 16000000.0
#define SERVICE_CYCLES 1000u /* 62.5 µs of AVR time between pacing and I/O checks */
#define TIMER2_COMPA_VECT 7
#define TIMER2_COMPB_VECT 8
#define ADDR_TCCR0B 0x45
#define ADDR_PORTB 0x25
#define ADDR_PORTC 0x28
#define ADDR_PORTD 0x2B
#define ADDR_OCR1AL 0x88
#define ADDR_OCR1BL 0x8A

static avr_t *avr;
static FILE *rec;
static volatile sig_atomic_t stop_requested;

/* ---------------------------------------------------------------- options */
static const char *elf_path, *log_path;
static double speed = 1.0, clock_ppm = 0.0;
static int reset_on_open = 1, control_fd = -1, pwm_pin = 9;
static const char *bootloader_path = NULL;
static double max_seconds = 0.0;

/* ---------------------------------------------------------------- log */
static void logline(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void logline(const char *fmt, ...) {
    if (!rec) return;
    va_list ap;
    va_start(ap, fmt);
    vfprintf(rec, fmt, ap);
    va_end(ap);
}

/* Our write hooks run after the register's own handler (timer, port), which they chain to: simavr's
 * shared-register muxer has too few slots for all of them. */
struct chained { avr_io_write_t c; void *param; void *ours; };
static struct chained chain[0x100];

static void chained_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    struct chained *ch = param;
    if (ch->c) ch->c(a, addr, v, ch->param);
    else a->data[addr] = v;
    ((avr_io_write_t)ch->ours)(a, addr, v, NULL);
}

static void hook_write(avr_io_addr_t addr, avr_io_write_t ours) {
    avr_io_addr_t io = AVR_DATA_TO_IO(addr);
    struct chained *ch = &chain[addr & 0xFF];
    ch->c = avr->io[io].w.c;
    ch->param = avr->io[io].w.param;
    ch->ours = (void *)ours;
    avr->io[io].w.c = chained_write;
    avr->io[io].w.param = ch;
}

static void on_output_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)param;
    uint16_t code = (uint16_t)(v | ((uint16_t)a->data[addr + 1] << 8)); /* high byte is written first */
    logline("O %llu %u\n", (unsigned long long)a->cycle, code);
}

/* The ATmega328P lays out each port as PINx, DDRx, PORTx at 0x23 + 3k (k = 0, 1, 2 for B, C, D): a change
 * of DDRx is recorded as "R" (direction), of PORTx as "P" (output levels). */
#define ADDR_DDRB 0x24
static uint8_t pin_reg_last[2][3]; /* [0]: DDR, [1]: PORT */
static void on_pin_register_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)param;
    int port = (addr - ADDR_DDRB) / 3, is_port = (addr - ADDR_DDRB) % 3 == 1;
    if (v == pin_reg_last[is_port][port]) return;
    pin_reg_last[is_port][port] = v;
    logline("%c %llu %c %u\n", is_port ? 'P' : 'R', (unsigned long long)a->cycle, "BCD"[port], v);
}

/* Timer1's configuration (the PWM's mode, TOP and pin connection) and the data-direction registers */
#define ADDR_TCCR1A 0x80
#define ADDR_TCCR1B 0x81
#define ADDR_ICR1L 0x86
#define ADDR_DDRC 0x27
#define ADDR_DDRD 0x2A
static unsigned config_last[3] = {~0u, ~0u, ~0u};
static void on_config_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)param;
    int i = addr == ADDR_TCCR1A ? 0 : addr == ADDR_TCCR1B ? 1 : 2;
    unsigned now = addr == ADDR_ICR1L ? (unsigned)(v | (a->data[addr + 1] << 8)) : v;
    if (now == config_last[i]) return; /* the output writes TCCR1A often; only changes are recorded */
    config_last[i] = now;
    logline("C %llu %s %u\n", (unsigned long long)a->cycle, (const char *[]){"TCCR1A", "TCCR1B", "ICR1"}[i], now);
}

static uint8_t tccr0b_last;
static void on_tccr0b_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)addr; (void)param;
    if ((v & 7u) && !(tccr0b_last & 7u)) logline("T %llu\n", (unsigned long long)a->cycle);
    tccr0b_last = v;
}

/* the output-rate interrupt: pending -> enter -> exit */
struct vec_trace { int vector; avr_cycle_count_t pending, enter; };
static struct vec_trace traces[2] = {{TIMER2_COMPA_VECT, 0, 0}, {TIMER2_COMPB_VECT, 0, 0}};

static void on_vec_pending(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    struct vec_trace *t = param;
    if (value) t->pending = avr->cycle;
}

static void on_vec_running(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq;
    struct vec_trace *t = param;
    if (value) {
        t->enter = avr->cycle;
    } else if (t->enter) {
        logline("I %d %llu %llu %llu\n", t->vector, (unsigned long long)t->pending,
                (unsigned long long)t->enter, (unsigned long long)avr->cycle);
        t->enter = 0;
    }
}

/* resets: chained behind the core's own reset hook */
static void (*core_reset)(struct avr_t *);
static const char *next_reset_reason = "watchdog"; /* the only other source of a reset here */
static int extint_fix_due;
/* simavr polls INT0/INT1 every cycle while their pins (2 and 3, feet here) are low, to emulate a
 * low-level interrupt; the firmware never enables them, and the poll would slow the run tenfold */
static void extint_fix(void) {
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);
    extint_fix_due = 0;
}
static void on_reset(struct avr_t *a) {
    if (core_reset) core_reset(a);
    extint_fix_due = 1; /* after the IO modules' own reset, which turns the poll back on */
    memset(pin_reg_last, 0, sizeof pin_reg_last);
    config_last[0] = config_last[1] = config_last[2] = ~0u;
    tccr0b_last = 0;
    logline("B %llu %s\n", (unsigned long long)a->cycle, next_reset_reason);
    next_reset_reason = "watchdog";
}

/* ---------------------------------------------------------------- MCP4725 DAC on the TWI bus */
/* A separate chip: it keeps its code through the AVR's resets and powers up with its EEPROM's code
 * (mid-scale from the factory). Fast write (2 bytes), write DAC register (3 bytes, C = 010), write
 * DAC register and EEPROM (C = 011), and the 5-byte read are modelled. */
static int dac_address = -1; /* 7-bit; -1: no DAC */
static avr_irq_t *dac_irq;
static struct {
    int selected, reading, index;
    uint8_t cmd[3];
    uint16_t code, eeprom;
    uint8_t pd, eeprom_pd;
} dac;

static void dac_set(uint16_t code, uint8_t pd) {
    dac.code = code & 0x0FFFu;
    dac.pd = pd;
    logline("D %llu %u %u\n", (unsigned long long)avr->cycle, dac.code, dac.pd);
}

static void dac_in(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP) {
        if (dac.selected && !dac.reading) {
            uint8_t c0 = dac.cmd[0];
            if (dac.index >= 2 && (c0 & 0xC0u) == 0) {
                dac_set((uint16_t)(((c0 & 0x0Fu) << 8) | dac.cmd[1]), (uint8_t)((c0 >> 4) & 3u));
            } else if (dac.index >= 3 && ((c0 >> 5) == 2u || (c0 >> 5) == 3u)) {
                uint16_t code = (uint16_t)((dac.cmd[1] << 4) | (dac.cmd[2] >> 4));
                dac_set(code, (uint8_t)((c0 >> 1) & 3u));
                if ((c0 >> 5) == 3u) {
                    dac.eeprom = code;
                    dac.eeprom_pd = (uint8_t)((c0 >> 1) & 3u);
                    logline("E %llu %u\n", (unsigned long long)avr->cycle, code);
                }
            }
        }
        dac.selected = 0;
    }
    if (v.u.twi.msg & TWI_COND_START) {
        dac.selected = (v.u.twi.addr >> 1) == dac_address;
        dac.reading = v.u.twi.addr & 1;
        dac.index = 0;
        if (dac.selected) avr_raise_irq(dac_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    }
    if (!dac.selected) return;
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(dac_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
        if (dac.index < 3) dac.cmd[dac.index] = v.u.twi.data;
        dac.index++;
    }
    if (v.u.twi.msg & TWI_COND_READ) {
        uint8_t out[5] = {(uint8_t)(0x80u | (dac.pd << 1)), (uint8_t)(dac.code >> 4), (uint8_t)((dac.code & 15u) << 4),
                          (uint8_t)((dac.eeprom_pd << 5) | (dac.eeprom >> 8)), (uint8_t)(dac.eeprom & 0xFFu)};
        uint8_t b = dac.index < 5 ? out[dac.index] : 0xFF;
        dac.index++;
        avr_raise_irq(dac_irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, b));
    }
}

/* simavr 1.6 marks TWINT "sticky" and never clears it when the program writes it 1, as the hardware
 * does; a polled TWI driver would then see every step complete at once. Clear it after the write
 * (simavr's own handler has run and scheduled the next status, which sets TWINT again). */
#define ADDR_TWCR 0xBC
static void on_twcr_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param) {
    (void)param;
    if (v & 0x80u) a->data[addr] &= (uint8_t)~0x80u;
}

static void dac_attach(void) {
    static const char *names[2] = {[TWI_IRQ_INPUT] = "8>mcp4725.out", [TWI_IRQ_OUTPUT] = "32<mcp4725.in"};
    dac_irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
    avr_irq_register_notify(dac_irq + TWI_IRQ_OUTPUT, dac_in, NULL);
    avr_connect_irq(dac_irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), dac_irq + TWI_IRQ_OUTPUT);
    dac.eeprom = 0x800; /* factory default: mid-scale */
    dac_set(dac.eeprom, 0);
}

/* ---------------------------------------------------------------- UART <-> pty */
static int pty_master = -1, pty_slave = -1, inotify_fd = -1;
static char pty_name[128];
static int uart_xon = 1;
static uint8_t rx_buf[512];
static size_t rx_len, rx_done;
static avr_cycle_count_t rx_due; /* the AVR cycle at which these bytes arrived (see service_pty) */
static uint8_t tx_buf[4096];
static avr_cycle_count_t tx_due[4096]; /* a byte reaches the host once its stop bit is on the line */
static size_t tx_len;
static unsigned long long tx_dropped;
static avr_irq_t *uart_in;

#define ADDR_UCSR0A 0xC0
#define ADDR_UBRR0L 0xC4
#define ADDR_UBRR0H 0xC5
static avr_cycle_count_t uart_byte_cycles(void) {
    unsigned ubrr = avr->data[ADDR_UBRR0L] | ((unsigned)(avr->data[ADDR_UBRR0H] & 0x0F) << 8);
    unsigned per_bit = (ubrr + 1) * ((avr->data[ADDR_UCSR0A] & 2u) ? 8u : 16u);
    return 10u * per_bit; /* start, 8 data, stop */
}

/* simavr 1.6 times every UART byte as 11 bits (avr_uart.c counts a parity bit even with parity off), so
 * the emulated line ran at 10/11 of the UNO's: an 8N1 byte is 10 bits. The UART's byte time is set to the
 * line's true one, after every write of the baud registers (simavr recomputes it then). */
static avr_uart_t *uart0;
static void true_uart_timing(void) {
    if (uart0 == NULL) {
        for (avr_io_t *io = avr->io_port; io != NULL; io = io->next)
            if (io->kind != NULL && strcmp(io->kind, "uart") == 0 && ((avr_uart_t *)io)->name == '0') uart0 = (avr_uart_t *)io;
        if (uart0 == NULL) return;
    }
    uart0->cycles_per_byte = uart_byte_cycles();
}

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq; (void)param;
    if (tx_len < sizeof tx_buf) {
        /* simavr hands the byte over when UDR0 is written; it is on the wire one byte time later */
        avr_cycle_count_t due = avr->cycle + uart_byte_cycles();
        if (tx_len && due < tx_due[tx_len - 1] + uart_byte_cycles()) due = tx_due[tx_len - 1] + uart_byte_cycles();
        tx_due[tx_len] = due;
        tx_buf[tx_len++] = (uint8_t)value;
    } else {
        tx_dropped++;
    }
}
static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xon = 1; }
static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; uart_xon = 0; }

static void flush_pty(void) {
    tcflush(pty_slave, TCIOFLUSH);
    tcflush(pty_master, TCIOFLUSH);
    uint8_t junk[256];
    while (read(pty_master, junk, sizeof junk) > 0) {}
    rx_len = rx_done = 0;
    tx_len = 0;
}

#define ADDR_MCUSR 0x54
static void external_reset(void) {
    next_reset_reason = "external";
    avr_reset(avr);
    avr->data[ADDR_MCUSR] |= 1u << 1; /* EXTRF, as the reset pin sets it (no bootloader here to clear it) */
}

/* The AVR cycle that corresponds to the wall clock now (set by the run loop before each service). */
static avr_cycle_count_t wall_cycle;

static void service_pty(void) {
    /* host opened the terminal: like DTR on an UNO */
    if (inotify_fd >= 0) {
        char ev[1024];
        ssize_t n;
        int opened = 0;
        while ((n = read(inotify_fd, ev, sizeof ev)) > 0) {
            for (char *p = ev; p < ev + n;) {
                struct inotify_event *e = (struct inotify_event *)p;
                if (e->mask & IN_OPEN) opened = 1;
                p += sizeof *e + e->len;
            }
        }
        if (opened) {
            flush_pty();
            if (reset_on_open) external_reset();
        }
    }
    true_uart_timing();
    /* host -> AVR, while the UART's input FIFO has room */
    /* bytes that arrive while the run is behind the pace reach the UART at the AVR time of their arrival,
       not earlier: the firmware's timestamps then stay true to the wall clock */
    if (rx_done == rx_len) {
        ssize_t n = read(pty_master, rx_buf, sizeof rx_buf);
        if (n > 0) { rx_len = (size_t)n; rx_done = 0; rx_due = wall_cycle; }
    }
    if (avr->cycle >= rx_due)
        while (uart_xon && rx_done < rx_len) avr_raise_irq(uart_in, rx_buf[rx_done++]);
    /* AVR -> host, each byte once it has been sent; dropped when nobody reads (the pty buffer is full) */
    size_t ready = 0;
    while (ready < tx_len && tx_due[ready] <= avr->cycle) ready++;
    if (ready) {
        ssize_t n = write(pty_master, tx_buf, ready);
        if (n > 0) {
            memmove(tx_buf, tx_buf + n, tx_len - (size_t)n);
            memmove(tx_due, tx_due + n, (tx_len - (size_t)n) * sizeof tx_due[0]);
            tx_len -= (size_t)n;
        } else if (n < 0 && errno == EAGAIN && tx_len > sizeof tx_buf / 2) {
            tx_dropped += tx_len;
            tx_len = 0;
        }
    }
}

/* ---------------------------------------------------------------- hangs */
static avr_flashaddr_t find_spin(void) {
    /* avr-libc's _exit: cli; __stop_program: rjmp __stop_program */
    for (uint32_t a = 0; a + 3 < avr->flashend; a += 2) {
        uint16_t w0 = (uint16_t)(avr->flash[a] | (avr->flash[a + 1] << 8));
        uint16_t w1 = (uint16_t)(avr->flash[a + 2] | (avr->flash[a + 3] << 8));
        if (w0 == 0x94F8 && w1 == 0xCFFF) return a;
    }
    return 0;
}

static void inject_hang(int interrupts_off) {
    avr_flashaddr_t spin = find_spin();
    if (!spin) {
        fprintf(stderr, "hilc-emu: the firmware has no 'cli; rjmp .' (_exit) to hang in; hang ignored\n");
        return;
    }
    avr->pc = interrupts_off ? spin : spin + 2;
    avr->state = cpu_Running; /* also out of an idle sleep */
    if (!interrupts_off) avr_sreg_set(avr, S_I, 1); /* a main loop stuck with interrupts enabled */
    logline("H %llu %s\n", (unsigned long long)avr->cycle, interrupts_off ? "hang" : "spin");
}

/* The firmware paints the free RAM above its static data (_end) with 0xC5 at boot; the untouched run
 * above _end is what the stack never reached. */
static long paint_start = -1;
static void log_stack(void) {
    if (paint_start < 0) return;
    long a = paint_start, top = avr->ramend;
    while (a <= top && avr->data[a] == 0xC5) a++;
    logline("K %llu %ld %ld\n", (unsigned long long)avr->cycle, a - paint_start, top - a + 1);
}

static void poke(const char *args) {
    unsigned addr, value;
    if (sscanf(args, "%x %x", &addr, &value) != 2 || addr > avr->ramend || value > 0xFFu) {
        fprintf(stderr, "hilc-emu: poke needs ADDR VALUE in hex, ADDR <= %x and VALUE <= ff\n", avr->ramend);
        return;
    }
    avr->data[addr] = (uint8_t)value;
    logline("W %llu %x %x\n", (unsigned long long)avr->cycle, addr, value);
}

static char ctl_buf[256];
static size_t ctl_len;
static void service_control(void) {
    if (control_fd < 0) return;
    ssize_t n = read(control_fd, ctl_buf + ctl_len, sizeof ctl_buf - 1 - ctl_len);
    if (n == 0) { stop_requested = 1; return; }
    if (n < 0) return;
    ctl_len += (size_t)n;
    char *nl;
    while ((nl = memchr(ctl_buf, '\n', ctl_len)) != NULL) {
        *nl = 0;
        if (!strcmp(ctl_buf, "reset")) external_reset();
        else if (!strcmp(ctl_buf, "hang")) inject_hang(1);
        else if (!strcmp(ctl_buf, "spin")) inject_hang(0);
        else if (!strcmp(ctl_buf, "quit")) stop_requested = 1;
        else if (!strcmp(ctl_buf, "stack")) log_stack();
        else if (!strncmp(ctl_buf, "poke ", 5)) poke(ctl_buf + 5);
        else if (!strcmp(ctl_buf, "mark")) {  /* a barrier: every record before now is in the file */
            logline("M %llu\n", (unsigned long long)avr->cycle);
            if (rec) fflush(rec);
        }
        else if (ctl_buf[0]) fprintf(stderr, "hilc-emu: unknown command '%s' (reset, hang, spin, stack, poke, quit)\n", ctl_buf);
        size_t used = (size_t)(nl - ctl_buf) + 1;
        memmove(ctl_buf, ctl_buf + used, ctl_len - used);
        ctl_len -= used;
    }
    if (ctl_len == sizeof ctl_buf - 1) ctl_len = 0;
}

/* ---------------------------------------------------------------- pacing */
static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Intel HEX into flash (simavr 1.6's reader stops at record type 03, which avr-objcopy writes for Optiboot):
   data (00), end (01), segment and linear base (02, 04); start addresses (03, 05) are ignored. *start is the
   lowest address written. Returns 0, or 1 with a message naming the line. */
static int load_ihex(const char *path, uint8_t *flash, uint32_t size, uint32_t *start) {
    FILE *f = fopen(path, "r");
    if (!f) { fprintf(stderr, "hilc-emu: cannot read %s: %s\n", path, strerror(errno)); return 1; }
    char line[600];
    uint32_t base = 0, lowest = 0xffffffffu;
    int lineno = 0, ended = 0;
    while (!ended && fgets(line, sizeof line, f)) {
        lineno++;
        size_t len = strcspn(line, "\r\n");
        if (len == 0) continue;
        uint8_t rec[300];
        size_t n = 0;
        if (line[0] != ':' || len % 2 == 0 || len < 11) goto bad;
        for (size_t i = 1; i + 1 < len + 1 && n < sizeof rec; i += 2) {
            unsigned v;
            if (sscanf(line + i, "%2x", &v) != 1) goto bad;
            rec[n++] = (uint8_t)v;
        }
        uint8_t sum = 0;
        for (size_t i = 0; i < n; i++) sum += rec[i];
        if (sum != 0 || n != (size_t)rec[0] + 5) goto bad;
        uint32_t addr = base + ((uint32_t)rec[1] << 8 | rec[2]);
        switch (rec[3]) {
        case 0:
            if (addr + rec[0] > size) {
                fprintf(stderr, "hilc-emu: %s line %d: data at 0x%x is beyond the flash\n", path, lineno, addr);
                fclose(f);
                return 1;
            }
            memcpy(flash + addr, rec + 4, rec[0]);
            if (addr < lowest) lowest = addr;
            break;
        case 1: ended = 1; break;
        case 2: base = ((uint32_t)rec[4] << 8 | rec[5]) << 4; break;
        case 4: base = ((uint32_t)rec[4] << 8 | rec[5]) << 16; break;
        default: break; /* 03, 05: start addresses */
        }
        continue;
    bad:
        fprintf(stderr, "hilc-emu: %s line %d is not an Intel HEX record\n", path, lineno);
        fclose(f);
        return 1;
    }
    fclose(f);
    if (lowest == 0xffffffffu) { fprintf(stderr, "hilc-emu: %s holds no data\n", path); return 1; }
    *start = lowest;
    return 0;
}

/* simavr's own sleep callback sleeps on the wall clock; the run loop paces instead */
static void no_sleep(struct avr_t *a, avr_cycle_count_t how_long) { (void)a; (void)how_long; }

static void on_signal(int sig) { (void)sig; stop_requested = 1; }

static void usage(void) {
    fprintf(stderr,
            "usage: hilc-emu FIRMWARE.elf [--speed X] [--clock-ppm P] [--log FILE] [--pwm-pin 9|10 | --dac-address A]\n"
            "                [--no-reset-on-open] [--control-fd N] [--max-seconds S] [--bootloader FILE.hex]\n"
            "  --bootloader F   load this bootloader (Optiboot) and start there at every reset (BOOTRST); the\n"
            "                   FIRMWARE.elf is then optional (empty flash)\n"
            "  --speed X        run X times the wall clock (default 1; 0: as fast as the host can)\n"
            "  --clock-ppm P    the AVR's clock runs 1 + P*1e-6 times the host's (default 0)\n"
            "  --log FILE       record outputs, pins, resets and interrupt timing (see the source's header)\n"
            "  --pwm-pin 9|10   the amplifier output: OCR1A (pin 9) or OCR1B (pin 10)\n"
            "  --dac-address A  the amplifier output: an MCP4725 DAC at 7-bit I2C address A\n"
            "  --max-seconds S  stop after S seconds of AVR time\n");
    exit(2);
}

int main(int argc, char **argv) {
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = (i + 1 < argc) ? argv[i + 1] : NULL;
        if (!strcmp(a, "--speed") && v) { speed = atof(v); i++; }
        else if (!strcmp(a, "--clock-ppm") && v) { clock_ppm = atof(v); i++; }
        else if (!strcmp(a, "--log") && v) { log_path = v; i++; }
        else if (!strcmp(a, "--pwm-pin") && v) { pwm_pin = atoi(v); i++; }
        else if (!strcmp(a, "--dac-address") && v) { dac_address = (int)strtol(v, NULL, 0); i++; }
        else if (!strcmp(a, "--stack-paint-start") && v) { paint_start = strtol(v, NULL, 0); i++; }
        else if (!strcmp(a, "--control-fd") && v) { control_fd = atoi(v); i++; }
        else if (!strcmp(a, "--max-seconds") && v) { max_seconds = atof(v); i++; }
        else if (!strcmp(a, "--no-reset-on-open")) reset_on_open = 0;
        else if (!strcmp(a, "--bootloader") && v) { bootloader_path = v; i++; }
        else if (a[0] == '-' ) usage();
        else if (!elf_path) elf_path = a;
        else usage();
    }
    if ((!elf_path && !bootloader_path) || speed < 0 || (pwm_pin != 9 && pwm_pin != 10) || !(fabs(clock_ppm) < 1e5))
        usage();

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    strcpy(fw.mmcu, "atmega328p");
    if (elf_path && elf_read_firmware(elf_path, &fw) != 0) {
        fprintf(stderr, "hilc-emu: cannot read %s as an AVR ELF file (build it with host-ilc firmware build)\n", elf_path);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) { fprintf(stderr, "hilc-emu: this simavr has no atmega328p\n"); return 1; }
    avr_init(avr);
    avr->log = LOG_ERROR;
    fw.frequency = (uint32_t)F_CPU_HZ;
    if (elf_path) avr_load_firmware(avr, &fw);
    else memset(avr->flash, 0xff, avr->flashend + 1); /* erased flash */
    if (bootloader_path) {
        uint32_t start = 0;
        if (load_ihex(bootloader_path, avr->flash, avr->flashend + 1, &start) != 0) return 1;
        avr->reset_pc = start; /* BOOTRST: every reset starts the bootloader */
        avr->pc = start;
        avr->codeend = avr->flashend;
    }
    avr->frequency = (uint32_t)F_CPU_HZ;
    avr->data[ADDR_MCUSR] |= 1u << 0; /* PORF */

    if (log_path) {
        rec = fopen(log_path, "w");
        if (!rec) { fprintf(stderr, "hilc-emu: cannot write %s: %s\n", log_path, strerror(errno)); return 1; }
        setvbuf(rec, NULL, _IOFBF, 1 << 16);
        logline("# host-ilc emulator log v1: %s%s at 16 MHz, speed %g, clock %+g ppm\n", elf_path ? elf_path : "empty flash",
                bootloader_path ? " with a bootloader" : "", speed, clock_ppm);
        logline("B 0 power\n");
    }
    if (dac_address >= 0) {
        dac_attach();
        hook_write(ADDR_TWCR, on_twcr_write);
    }
    else hook_write(pwm_pin == 9 ? ADDR_OCR1AL : ADDR_OCR1BL, on_output_write);
    hook_write(ADDR_TCCR1A, on_config_write);
    hook_write(ADDR_TCCR1B, on_config_write);
    hook_write(ADDR_ICR1L, on_config_write);
    hook_write(ADDR_DDRB, on_pin_register_write);
    hook_write(ADDR_DDRC, on_pin_register_write);
    hook_write(ADDR_DDRD, on_pin_register_write);
    hook_write(ADDR_PORTB, on_pin_register_write);
    hook_write(ADDR_PORTC, on_pin_register_write);
    hook_write(ADDR_PORTD, on_pin_register_write);
    hook_write(ADDR_TCCR0B, on_tccr0b_write);
    for (int i = 0; i < 2; i++) {
        avr_irq_t *irq = avr_get_interrupt_irq(avr, (uint8_t)traces[i].vector);
        if (irq) {
            avr_irq_register_notify(irq + AVR_INT_IRQ_PENDING, on_vec_pending, &traces[i]);
            avr_irq_register_notify(irq + AVR_INT_IRQ_RUNNING, on_vec_running, &traces[i]);
        }
    }
    avr->sleep = no_sleep;
    extint_fix();
    core_reset = avr->reset;
    avr->reset = on_reset;

    /* UART0 <-> pty */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP); /* no usleep per poll: Optiboot polls the UART */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_uart_xoff, NULL);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    if (openpty(&pty_master, &pty_slave, pty_name, NULL, NULL) < 0) {
        fprintf(stderr, "hilc-emu: cannot create a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    struct termios tio;
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    /* the slave stays open here too, so the master never sees a hang-up when the host closes it */
    inotify_fd = inotify_init1(IN_NONBLOCK | IN_CLOEXEC);
    if (inotify_fd >= 0 && inotify_add_watch(inotify_fd, pty_name, IN_OPEN) < 0) {
        close(inotify_fd);
        inotify_fd = -1;
    }
    if (reset_on_open && inotify_fd < 0) fprintf(stderr, "hilc-emu: cannot watch %s; no reset on open\n", pty_name);
    if (control_fd >= 0) fcntl(control_fd, F_SETFL, fcntl(control_fd, F_GETFL) | O_NONBLOCK);

    prctl(PR_SET_TIMERSLACK, 1UL, 0, 0, 0); /* sleeps end on time, not up to 50 µs late */
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    printf("pty %s\n", pty_name);
    fflush(stdout);

    const double rate = F_CPU_HZ * (1.0 + clock_ppm * 1e-6) * speed; /* cycles per wall second */
    const double wall0 = now_s();
    const avr_cycle_count_t cycle0 = avr->cycle;
    avr_cycle_count_t next_service = cycle0 + SERVICE_CYCLES, next_status = cycle0 + (avr_cycle_count_t)F_CPU_HZ;
    const avr_cycle_count_t stop_at = max_seconds > 0 ? cycle0 + (avr_cycle_count_t)(max_seconds * F_CPU_HZ) : 0;
    double max_lag = 0.0;
    unsigned flushes = 0;
    int lagging = 0;
    int state = cpu_Running;
    while (!stop_requested) {
        state = avr_run(avr);
        if (extint_fix_due) extint_fix();
        if (state == cpu_Done || state == cpu_Crashed) break;
        if (avr->cycle < next_service) continue;
        next_service = avr->cycle + SERVICE_CYCLES;
        service_control();
        double wall = now_s() - wall0;
        wall_cycle = rate > 0 ? cycle0 + (avr_cycle_count_t)(wall * rate) : avr->cycle;
        service_pty();
        if (rate > 0) {
            double target = (double)(avr->cycle - cycle0) / rate;
            if (target > wall + 2e-5) {
                double d = target - wall;
                struct timespec ts = {(time_t)d, (long)((d - floor(d)) * 1e9)};
                nanosleep(&ts, NULL);
            } else if (wall - target > max_lag) {
                max_lag = wall - target;
            }
            if (wall - target > 1e-3 && !lagging) {
                lagging = 1; /* record where the pace was lost (the host did not run us in time) */
                logline("L %llu %.3f\n", (unsigned long long)avr->cycle, (wall - target) * 1e3);
            } else if (wall - target < 1e-4) {
                lagging = 0;
            }
        }
        if (avr->cycle >= next_status) {
            next_status += (avr_cycle_count_t)F_CPU_HZ;
            logline("S %llu %.6f %.4f\n", (unsigned long long)avr->cycle, wall,
                    wall > 0 ? (double)(avr->cycle - cycle0) / F_CPU_HZ / wall : 0.0);
            if (rec) fflush(rec);
        } else if (rec && ++flushes % 4 == 0) {
            fflush(rec);
        }
        if (stop_at && avr->cycle >= stop_at) break;
    }
    double wall = now_s() - wall0;
    log_stack();
    if (rec) fclose(rec);
    fprintf(stderr, "hilc-emu: %.3f s of AVR time in %.3f s (%.2fx), largest lag behind the pace %.1f ms, %llu bytes "
                    "to the host dropped, state %d\n",
            (double)(avr->cycle - cycle0) / F_CPU_HZ, wall, wall > 0 ? (avr->cycle - cycle0) / F_CPU_HZ / wall : 0.0,
            max_lag * 1e3, tx_dropped, state);
    return state == cpu_Crashed ? 3 : 0;
}
