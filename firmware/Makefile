# Host build of the protocol core and its test harness; `make sketch` prepares the
# Arduino sketch folder. The pytest suite builds the harness itself in a temp dir.
CC ?= gcc
CFLAGS ?= -std=c99 -Wall -Wextra -Werror -pedantic -O2

bridge_host: bridge_core.c bridge_core.h bridge_host.c
	$(CC) $(CFLAGS) bridge_core.c bridge_host.c -o $@

sketch:
	cp bridge_core.c bridge_core.h bridge_firmware/

clean:
	rm -f bridge_host bridge_firmware/bridge_core.c bridge_firmware/bridge_core.h

.PHONY: sketch clean

# ATmega328P build of the sketch with avr-gcc and the Arduino core (Debian:
# apt-get install gcc-avr avr-libc arduino-core-avr), then its flash and RAM use.
ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
AVR_BUILD ?= build-avr
AVR_FLAGS = -mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_UNO \
	-DARDUINO_ARCH_AVR -Os -ffunction-sections -fdata-sections \
	-I$(ARDUINO_AVR)/cores/arduino -I$(ARDUINO_AVR)/variants/standard -I.

avr:
	rm -rf $(AVR_BUILD) && mkdir -p $(AVR_BUILD)
	(echo '#include <Arduino.h>'; cat bridge_firmware/bridge_firmware.ino) > $(AVR_BUILD)/sketch.cpp
	cd $(AVR_BUILD) && for f in $(ARDUINO_AVR)/cores/arduino/*.c; do \
		avr-gcc $(AVR_FLAGS:-I.=-I..) -std=gnu11 -c $$f -o core_$$(basename $$f).o || exit 1; done
	cd $(AVR_BUILD) && for f in $(ARDUINO_AVR)/cores/arduino/*.cpp; do \
		avr-g++ $(AVR_FLAGS:-I.=-I..) -std=gnu++11 -DDECIMAL_DIG=17 -fno-exceptions -fno-threadsafe-statics \
		-c $$f -o core_$$(basename $$f).o || exit 1; done
	cd $(AVR_BUILD) && for f in $(ARDUINO_AVR)/cores/arduino/*.S; do \
		avr-gcc $(AVR_FLAGS:-I.=-I..) -x assembler-with-cpp -c $$f -o core_$$(basename $$f).o || exit 1; done
	avr-gcc $(AVR_FLAGS) -std=gnu11 -Wall -Wextra -c bridge_core.c -o $(AVR_BUILD)/bridge_core.o
	avr-g++ $(AVR_FLAGS) -std=gnu++11 -Wall -fno-exceptions -fno-threadsafe-statics \
		-c $(AVR_BUILD)/sketch.cpp -o $(AVR_BUILD)/sketch.o
	avr-gcc -mmcu=atmega328p -Os -Wl,--gc-sections -o $(AVR_BUILD)/bridge_firmware.elf \
		$(AVR_BUILD)/sketch.o $(AVR_BUILD)/bridge_core.o $(AVR_BUILD)/core_*.o -lm
	avr-size --mcu=atmega328p -C $(AVR_BUILD)/bridge_firmware.elf

.PHONY: avr
