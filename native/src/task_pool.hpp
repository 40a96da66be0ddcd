// A small pool of worker threads for the CPU backend's frames in parallel: tasks go into one
// queue, the workers take them in order, and the thread that waits for them takes tasks too, so a
// pool of N threads has N - 1 workers of its own. Internal to the native library.
#pragma once
#include <condition_variable>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace sasl {

class TaskPool {
 public:
  explicit TaskPool(int threads);  // threads >= 1, the waiting thread included
  ~TaskPool();                     // waits for the tasks left, then stops the workers
  TaskPool(const TaskPool&) = delete;
  TaskPool& operator=(const TaskPool&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }
  void submit(std::function<void()> task);
  // Runs queued tasks on this thread until every task submitted so far has finished, then rethrows
  // the first exception a task threw (the other tasks still ran).
  void wait();
  // Runs these tasks now, ahead of everything queued: this thread takes them one after another and
  // an idle worker joins in. Returns when all of them have finished (rethrowing the first exception
  // one threw); tasks submitted earlier are left to the workers. For work that others wait on.
  void run_urgent(std::vector<std::function<void()>>& tasks);

 private:
  struct Task {
    std::function<void()> fn;
    int* urgent_left = nullptr;  // run_urgent's count of its tasks not yet finished
  };
  void work();
  void run(Task& task, std::unique_lock<std::mutex>& lock);

  std::mutex mutex_;
  std::condition_variable wake_;  // a task was queued, or the pool stops
  std::condition_variable idle_;  // a task finished
  std::deque<Task> queue_;
  int running_ = 0;
  bool stopping_ = false;
  std::exception_ptr error_, urgent_error_;
  std::vector<std::thread> workers_;
};

}  // namespace sasl
