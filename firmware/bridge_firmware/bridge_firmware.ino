/*
 * vpf_gym bridge firmware for an Arduino Uno/Nano (ATmega328P) between the host and
 * the two EV3 large motors of the robot. It runs the wheel-speed PID inner loop at
 * CONTROL_RATE Hz and speaks the protocol of ../PROTOCOL.md over the USB serial port
 * (or an HC-05 Bluetooth module on the same pins).
 *
 * Build: copy ../bridge_core.h and ../bridge_core.c into this folder (make -C .. sketch
 * does it), then compile with the Arduino IDE or `arduino-cli compile -b arduino:avr:uno`.
 *
 * Wiring (see docs/real_robot.md): an L298N-class dual H-bridge drives the motors
 * (EV3 cable pins 1/2 = M1/M2), the motor's tacho A (pin 5) goes to an interrupt pin and
 * tacho B (pin 6) to a plain input; pin 4 (4.3 V) and pin 3 (GND) power the encoder.
 * Wheel 1 is the RIGHT wheel, wheel 2 the LEFT wheel.
 *
 * Safety that does not depend on the host (docs/real_robot.md, "Safety"):
 *  - every SET_REFS is a lease of at most MAX_TTL_MS, whatever ttl the host asks for;
 *  - the references slew at most ACCEL_LIMIT; STOP, the lease and the e-stop brake at once;
 *  - an e-stop button (normally open, to GND) on ESTOP_PIN, or an ESTOP message, latches:
 *    no SET_REFS moves the motors again until a RELEASE (with the button up);
 *  - the AVR hardware watchdog (250 ms) is fed only while the control tick runs: a hung
 *    loop resets the board, which boots with the motors braked and reports
 *    FLAG_REBOOTED to the host.
 * The constants below are checked against vpf_gym's RobotConfig by
 * tests/test_real_firmware_constants.py.
 */
#include <avr/wdt.h>

#include "bridge_core.h"

#define BAUD 115200
#define CONTROL_RATE 100        /* [Hz] PID and watchdog rate (RobotConfig.control_rate) */
#define COUNTS_PER_REV 360      /* [counts] both edges of tacho A on an EV3 large motor */
#define SPEED_LIMIT_MRAD 15000  /* [mrad/s] reference saturation (RobotConfig.wheel_speed_limit) */
#define MAX_TTL_MS 500          /* [ms] longest lease the firmware grants */
#define ACCEL_LIMIT 100         /* [rad/s^2] slew limit of the references */
#define PID_KP 0.12f            /* [PWM per rad/s] RobotConfig.pid_kp */
#define PID_KI 2.0f             /* [PWM per rad] RobotConfig.pid_ki */
#define PID_KD 0.0f             /* [PWM s per rad] RobotConfig.pid_kd */
#define ESTOP_PIN 6             /* e-stop button to GND, internal pull-up: LOW = pressed */

/* pins: right wheel (1), left wheel (2) */
static const uint8_t ENC_A[2] = {2, 3};   /* interrupt-capable */
static const uint8_t ENC_B[2] = {4, 5};
static const uint8_t PWM_PIN[2] = {9, 10};
static const uint8_t DIR_A[2] = {7, 11};
static const uint8_t DIR_B[2] = {8, 12};
static const int8_t POLARITY[2] = {1, -1}; /* mirrored mounting: left motor runs reversed */

static volatile int32_t tacho[2];
static bc_core core;
static bc_pid pid[2];
static int32_t last_tacho[2];
static float speed[2]; /* [rad/s] filtered */
static uint8_t out[BC_MAX_REPLY];

static void on_edge(uint8_t i)
{
    /* on any edge of A: same levels on A and B -> one direction, different -> the other */
    bool a = digitalRead(ENC_A[i]), b = digitalRead(ENC_B[i]);
    tacho[i] += (a == b) ? POLARITY[i] : -POLARITY[i];
}
static void on_edge_right() { on_edge(0); }
static void on_edge_left() { on_edge(1); }

/* both bridge inputs high, enable on: the H-bridge shorts the motor, which brakes
   (PWM 0 would let the robot coast) */
static void brake(uint8_t i)
{
    digitalWrite(DIR_A[i], HIGH);
    digitalWrite(DIR_B[i], HIGH);
    analogWrite(PWM_PIN[i], 255);
}

static void drive(uint8_t i, float duty)
{
    duty *= POLARITY[i];
    digitalWrite(DIR_A[i], duty > 0.0f);
    digitalWrite(DIR_B[i], duty < 0.0f);
    analogWrite(PWM_PIN[i], (int)(fabs(duty) * 255.0f));
}

void setup()
{
    static const bc_config config = {CONTROL_RATE, COUNTS_PER_REV, SPEED_LIMIT_MRAD,
                                     MAX_TTL_MS, ACCEL_LIMIT};
    uint8_t i, cause = MCUSR;
    MCUSR = 0;
    wdt_disable(); /* a watchdog reset leaves it running: not during setup */
    for (i = 0; i < 2; ++i) {
        pinMode(ENC_A[i], INPUT_PULLUP);
        pinMode(ENC_B[i], INPUT_PULLUP);
        pinMode(PWM_PIN[i], OUTPUT);
        pinMode(DIR_A[i], OUTPUT);
        pinMode(DIR_B[i], OUTPUT);
        brake(i);
        bc_pid_init(&pid[i], PID_KP, PID_KI, PID_KD);
    }
    pinMode(ESTOP_PIN, INPUT_PULLUP);
    attachInterrupt(digitalPinToInterrupt(ENC_A[0]), on_edge_right, CHANGE);
    attachInterrupt(digitalPinToInterrupt(ENC_A[1]), on_edge_left, CHANGE);
    bc_core_init(&core, &config);
    if (cause & _BV(WDRF))
        bc_core_note_watchdog_reset(&core);
    Serial.begin(BAUD);
    wdt_enable(WDTO_250MS);
}

static bc_measurement measure()
{
    bc_measurement m;
    noInterrupts();
    m.tacho1 = tacho[0];
    m.tacho2 = tacho[1];
    interrupts();
    m.speed1_mrad = (int16_t)(speed[0] * 1000.0f);
    m.speed2_mrad = (int16_t)(speed[1] * 1000.0f);
    return m;
}

void loop()
{
    static uint32_t next_us = 0;
    const float dt = 1.0f / CONTROL_RATE;
    uint8_t i;

    if (bc_core_watchdog_ok(&core, millis()) || !core.ticked)
        wdt_reset(); /* only while the control tick runs (and before the first one) */
    while (Serial.available() > 0) {
        bc_measurement m = measure();
        size_t n = bc_core_feed(&core, (uint8_t)Serial.read(), millis(), &m, out);
        if (n)
            Serial.write(out, n);
    }

    if ((int32_t)(micros() - next_us) < 0)
        return;
    next_us += 1000000UL / CONTROL_RATE;

    /* e-stop pin (latches), lease (refs -> 0 once it expires), slew of the refs */
    bc_core_tick(&core, millis(), digitalRead(ESTOP_PIN) == LOW);
    {
        bc_measurement m = measure();
        int32_t now[2] = {m.tacho1, m.tacho2};
        for (i = 0; i < 2; ++i) {
            float raw = (now[i] - last_tacho[i]) * (6.2831853f / COUNTS_PER_REV) / dt;
            last_tacho[i] = now[i];
            speed[i] += 0.3f * (raw - speed[i]); /* first-order filter of the 1-count steps */
        }
    }
    if (core.flags & BC_FLAG_STOPPED) {
        for (i = 0; i < 2; ++i) {
            bc_pid_init(&pid[i], pid[i].kp, pid[i].ki, pid[i].kd);
            brake(i);
        }
        return;
    }
    drive(0, bc_pid_step(&pid[0], core.ref1_mrad / 1000.0f, speed[0], dt));
    drive(1, bc_pid_step(&pid[1], core.ref2_mrad / 1000.0f, speed[1], dt));
}
