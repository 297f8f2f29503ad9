#version 330 core
uniform vec2 screen;
in vec2 pos;
in vec4 color;
out vec4 v_color;
void main() {
    vec2 ndc = vec2(pos.x / screen.x * 2.0 - 1.0, 1.0 - pos.y / screen.y * 2.0);
    gl_Position = vec4(ndc, 0.0, 1.0);
    v_color = color;
}
